"""``hil report``: its files, a self-contained page, truncated and foreign inputs, --against."""

from __future__ import annotations

import json
import re
from html.parser import HTMLParser
from pathlib import Path

import pytest
from click.testing import CliRunner

from hil.cli.main import main
from hil.cli.report import default_out_dir, report
from tests.report import synth
from tests.report.conftest import Synthetic

#: Attributes through which a page can pull in something from outside itself.
URL_ATTRS = {"src", "href", "srcset", "action", "data", "poster", "xlink:href", "formaction",
             "background", "cite", "manifest"}
FOREIGN_TAGS = {"script", "link", "iframe", "object", "embed", "base", "audio", "video",
                "source", "track"}


class _Refs(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.urls: list[str] = []
        self.ids: list[str] = []
        self.tags: set[str] = set()
        self.styles: list[str] = []
        self._in_style = False

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.add(tag)
        self._in_style = tag == "style"
        self.urls += [v or "" for k, v in attrs if k in URL_ATTRS]
        self.ids += [v or "" for k, v in attrs if k == "id"]
        self.styles += [v or "" for k, v in attrs if k == "style" or "url(" in (v or "")]

    def handle_data(self, data: str) -> None:
        if self._in_style:
            self.styles.append(data)


def run_report(*args: str) -> str:
    res = CliRunner().invoke(report, list(args))
    assert res.exit_code == 0, res.output + repr(res.exception)
    return res.output


def test_files_of_a_report(synthetic_report: Path) -> None:
    doc = json.loads((synthetic_report / "report.json").read_text())
    assert set(doc["figures"]) >= {"outputs", "passivity", "attack_estimate", "events",
                                   "inter_event", "modes", "latency", "latency_cdf",
                                   "latency_time", "jitter"}
    for name in doc["figures"].values():
        assert (synthetic_report / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert doc["summary"]["scenario"] == "synthetic_pair"
    assert doc["latency"]["end_to_end"]["ticks"]["p50_ticks"] == 2


def test_page_references_nothing_outside_itself(synthetic_report: Path) -> None:
    page = (synthetic_report / "report.html").read_text()
    refs = _Refs()
    refs.feed(page)
    # inside the figures: links to their own parts, and the images of rasterized layers
    outside = [u for u in refs.urls if not (u.startswith("data:image/png;base64,")
                                            or u.startswith("#"))]
    assert outside == []
    assert not refs.tags & (FOREIGN_TAGS | {"img"})
    css = " ".join(refs.styles).lower()
    assert "@import" not in css
    assert set(re.findall(r"url\(([^)]*)\)", css)) <= {f"#{i}" for i in refs.ids}
    assert {u[1:] for u in refs.urls if u.startswith("#")} <= set(refs.ids)
    assert len(refs.ids) == len(set(refs.ids))
    # every figure is vector, inline
    figures = json.loads((synthetic_report / "report.json").read_text())["figures"]
    assert sorted(i for i in refs.ids if i.startswith("svg-")) == sorted(
        f"svg-{name}" for name in figures)


def test_json_to_stdout(synthetic: Synthetic, tmp_path: Path) -> None:
    out = run_report(str(synthetic.path), "-o", str(tmp_path), "--json")
    doc = json.loads(out)
    assert doc["recording"]["messages"] == synthetic.expected.messages
    assert (tmp_path / "report.html").exists()


def test_default_directory_is_next_to_the_recording(tmp_path: Path) -> None:
    assert default_out_dir(str(tmp_path / "run.mcap")) == tmp_path / "run_report"


def test_truncated_recording_still_reports(tmp_path: Path) -> None:
    whole = tmp_path / "whole.mcap"
    synth.write(whole, chunk_size=16 << 10)
    cut = tmp_path / "cut.mcap"
    data = whole.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.6)])
    output = run_report(str(cut), "-o", str(tmp_path / "rep"))
    doc = json.loads((tmp_path / "rep" / "report.json").read_text())
    r = doc["recording"]
    assert r["truncated"] is True
    assert 0 < r["messages"] < synth.TICKS * 12
    assert 0.2 < r["recovered_fraction"] < 1.0
    assert any("truncated" in n for n in doc["notes"])
    assert "truncated" in output
    assert "truncated" in (tmp_path / "rep" / "report.html").read_text()
    assert "outputs" in doc["figures"]


def test_unparsable_scenario_gives_a_report_without_designs(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    synth.write(path, scenario_text="name = [broken")
    run_report(str(path), "-o", str(tmp_path / "rep"))
    doc = json.loads((tmp_path / "rep" / "report.json").read_text())
    notes = [n for n in doc["notes"] if "real time" not in n]  # its health: see test_clock
    assert len(notes) == 1 and "scenario" in notes[0]
    assert all(a["miet_bound_s"] is None for a in doc["summary"]["agents"])
    assert doc["summary"]["agents"][0]["detected_at_s"] == pytest.approx(0.47)


def test_against_pairs_defense_with_no_defense(synthetic: Synthetic, tmp_path: Path) -> None:
    other = tmp_path / "nodef.mcap"
    synth.write(other, defense=False)
    output = run_report(str(synthetic.path), "-o", str(tmp_path / "rep"), "--against",
                        str(other))
    doc = json.loads((tmp_path / "rep" / "report.json").read_text())
    cmp = doc["comparison"]
    assert [s["title"] for s in cmp["sections"]] == [
        "Detection and events per agent", "Output spread and event rate per phase",
        "Latency per link", "Claims"]
    rows = {(s["key"], r["key"]): r["values"] for s in cmp["sections"] for r in s["rows"]}
    delay = rows[("agent", 1)]["detection delay [ms]"]
    assert delay["this"] == pytest.approx(70) and delay["delta"] == pytest.approx(0)
    assert rows[("link", "gateway -> controller")]["p50 [ms]"]["delta"] == pytest.approx(0)
    assert rows[("link", "end to end [ticks]")]["p50 [ms]"]["this"] == 2
    assert rows[("claim", "no_false_alarms")]["holds"]["delta"] == "same"
    assert "defense_helps" in {c["id"] for c in doc["summary"]["claims"]}
    assert "compare_spread" in doc["figures"]
    assert "Detection and events per agent" in output


@pytest.mark.parametrize("content", [b"", b"hello, not a recording\n", b"\x89MCAP0\r\n"])
def test_foreign_files_are_one_line_errors(tmp_path: Path, capsys, content: bytes) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(content)
    with pytest.raises(SystemExit) as exc:
        main(["report", str(bad), "-o", str(tmp_path / "rep")])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("hil: error: ") and str(bad) in err and "\n" not in err


def test_missing_file_is_a_one_line_error(tmp_path: Path, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["report", str(tmp_path / "absent.mcap")])
    assert exc.value.code == 2
    assert "cannot be read" in capsys.readouterr().err


@pytest.mark.parametrize(("typed", "hint"), [("chek", "Did you mean 'check'?"),
                                             ("repot", "Did you mean 'report'?"),
                                             ("zzz", "")])
def test_a_mistyped_verb_is_one_line_with_a_suggestion(typed: str, hint: str, capsys) -> None:
    with pytest.raises(SystemExit) as e:
        main([typed])
    err = capsys.readouterr().err
    assert e.value.code == 2 and f"No such command '{typed}'." in err and hint in err
    assert "Traceback" not in err


def test_the_verb_list_imports_no_verb_and_says_what_each_verb_says() -> None:
    """``hil --help`` lists the verbs from hil.cli.main.VERBS without importing them (a
    fresh interpreter: no verb module is loaded), and each short help is the verb's own."""
    import importlib
    import subprocess
    import sys

    from hil.cli.main import VERBS

    probe = ("import sys; from hil.cli.main import main\n"
             "try: main(['--help'])\nexcept SystemExit: pass\n"
             "print(sorted(m for m in sys.modules if m.startswith('hil.cli.') and "
             "m != 'hil.cli.main'), file=sys.stderr)")
    res = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         timeout=60)
    assert res.stderr.strip() == "[]", res.stderr
    for mod, attr, short in VERBS:
        assert attr in res.stdout
        cmd = getattr(importlib.import_module(f"hil.cli.{mod}"), attr)
        assert cmd.get_short_help_str(limit=500) == short, attr
