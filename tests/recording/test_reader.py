"""A recording cut anywhere reads as far as its last complete chunk; not-MCAP is one line."""

import numpy as np
import pytest

from hil.net.codec import Kind, encode
from hil.recording import RecordingError, RecordingWriter, read_recording


def _write(path, n=3000, flush_every=500):
    with RecordingWriter(str(path)) as w:
        for k in range(n):
            t = 1_765_000_000_000_000_000 + k * 1_000_123
            w.write("agent/1/y", Kind.Y, encode(Kind.Y, 1, k, t, k * 1e-3, np.array([k * 0.5])),
                    t + 137, t, k)
            if k % flush_every == flush_every - 1:
                w.flush()
        w.write_raw(w.json_channel("node/plant-1/health"), b'{"ticks": 3}', 5, 5, 0)


def test_whole_file_keeps_exact_nanosecond_times_and_json(tmp_path):
    _write(tmp_path / "a.mcap")
    r = read_recording(tmp_path / "a.mcap")
    s = r.series["agent/1/y"]
    assert not r.truncated and len(s) == 3000
    assert s.log_time.dtype == np.int64
    assert np.all(s.log_time - s.publish_time == 137)
    assert r.json["node/plant-1/health"][0].data == b'{"ticks": 3}'


@pytest.mark.parametrize("frac", [0.11, 0.37, 0.5, 0.73, 0.99])
def test_truncated_file_gives_its_complete_chunks(tmp_path, frac):
    _write(tmp_path / "a.mcap")
    data = (tmp_path / "a.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * frac)])
    r = read_recording(cut)
    assert r.truncated
    s = r.series.get("agent/1/y")
    n = 0 if s is None else len(s)
    assert n % 500 == 0 and n <= 3000  # whole flushed chunks only
    if s is not None:
        assert np.array_equal(s.seq, np.arange(n))


def test_not_mcap_is_a_one_line_error(tmp_path):
    p = tmp_path / "x.mcap"
    p.write_text("hello")
    with pytest.raises(RecordingError, match="not an MCAP file"):
        read_recording(p)
    with pytest.raises(RecordingError, match="cannot be read"):
        read_recording(tmp_path / "missing.mcap")
