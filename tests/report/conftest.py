"""A synthetic networked recording and its report, built once for the report tests."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest

from hil.report.analysis import Analysis, analyse
from tests.report import synth


@dataclass
class Synthetic:
    path: Path
    expected: synth.Expected
    analysis: Analysis


@pytest.fixture(scope="session")
def synthetic(tmp_path_factory: pytest.TempPathFactory) -> Synthetic:
    path = tmp_path_factory.mktemp("synthetic") / "run.mcap"
    expected = synth.write(path)
    return Synthetic(path, expected, analyse(path))


@pytest.fixture(scope="session")
def synthetic_report(synthetic: Synthetic, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The output directory of ``hil report`` on the synthetic recording."""
    from click.testing import CliRunner

    from hil.cli.report import report

    out = tmp_path_factory.mktemp("synthetic_report")
    res = CliRunner().invoke(report, [str(synthetic.path), "-o", str(out)])
    assert res.exit_code == 0, res.output
    return out
