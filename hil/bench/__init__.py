"""``hil bench``: every figure a ratio against a baseline measured in the same process and run.

The machine this runs on is shared and noisy (two cores, other jobs), so absolute timings move
by 2x between runs. A ratio against a baseline timed seconds apart in the same process moves
much less, and that is what the targets of the issues are checked against where they are
ratios. Absolute targets (x real time, microseconds, messages/s) are reported as measured.

One module per suite (sim, crypto, record, bus, capacity); each exposes ``run(quick) ->
list[Row]``. hil.bench.common holds the row type, the timing helpers and the machine facts;
hil.bench.scenarios generates large scenarios in memory; hil.bench.loops holds the loops
(per-agent Python loop, paced loop) that several suites time.
"""

from hil.bench.common import SUITES, Row, Target

__all__ = ["SUITES", "Row", "Target"]
