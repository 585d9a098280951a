"""The MCAP recording of a run: one layout for ``hil sim``, the recorder node and reports.

Layout (like rosbag2): one channel per key expression topic (``agent/<i>/y`` ...), message
encoding ``cdr`` with a ``ros2msg`` schema per kind (the codec of hil.net.codec, recorded
byte for byte as sent; health documents ``json`` with a JSON Schema),
``log_time`` = when the recorder received the message, ``publish_time`` = the sender's
``t_send``, ``sequence`` = the sender's sequence number. The scenario file is stored as a
metadata record ``scenario`` and as an attachment ``scenario.toml``; the run's facts (mode,
seed, run id, t0) as metadata ``run``.
"""

from hil.recording.reader import Recording, RecordingError, read_recording
from hil.recording.writer import RecordingWriter

__all__ = ["Recording", "RecordingError", "RecordingWriter", "read_recording"]
