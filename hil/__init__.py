"""hil: a networked hardware-in-the-loop emulator for passivity-based attack detection.

Implements Purohit and Jain, "Passivity-based Attack Identification and Mitigation with
Event-triggered Observer Feedback and Switching Controller". See README.md and docs/design.md.
"""

import time as _time

__version__ = "0.1.0"

#: When this process first imported hil (wall clock, ns): the launch that ``hil run``'s
#: start-up time counts from, imports included. Not the process's start in /proc, which is
#: when its pid was made: a shell runs the last command of ``bash -c "a && b"`` in its own
#: process, so that start included every command before it (a CI log printed 52 s for a
#: 23 s start-up). Python's own start before this line (about 20 ms) is not counted.
IMPORTED_NS = _time.time_ns()
