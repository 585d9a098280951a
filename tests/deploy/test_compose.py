"""Generated compose files: current, valid for docker-compose, and true to the CLI contract.

``docker-compose -f FILE config`` (Debian's docker-compose 1.29) parses, validates and
interpolates a compose file without a Docker daemon; the tests that need it skip when the
binary is absent (.ci/run installs it).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

from hil.cli.node import node as node_cmd
from hil.cli.run import run as run_cmd
from hil.deploy import yamlout
from hil.deploy.compose import ComposeOptions, compose_dict, generate
from tests.conftest import ROOT

COMMITTED = "docker/compose.paper_case_a.yaml"
COMMITTED_ARGS = ("scenarios/paper_case_a.toml", COMMITTED, "paper_case_a")
COMPOSE = shutil.which("docker-compose")
needs_compose = pytest.mark.skipif(COMPOSE is None, reason="docker-compose is not installed "
                                   "(apt-get install docker-compose; .ci/run does)")


def compose_config(path: Path, **env: str) -> subprocess.CompletedProcess:
    """``docker-compose -f path config`` (no daemon needed), in a clean project env."""
    assert COMPOSE is not None
    return subprocess.run([COMPOSE, "-f", str(path), "config"], capture_output=True, text=True,
                          timeout=60, env={**os.environ, "COMPOSE_PROJECT_NAME": "hiltest",
                                           **env})


def test_committed_file_is_current(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(ROOT)
    expected = generate(*COMMITTED_ARGS)
    assert (ROOT / COMMITTED).read_text() == expected, (
        f"{COMMITTED} is stale: regenerate it with: hil compose scenarios/paper_case_a.toml "
        f"-o {COMMITTED}")


@needs_compose
def test_committed_file_validates_and_takes_the_run_id_from_the_environment() -> None:
    res = compose_config(ROOT / COMMITTED, HIL_RUN_ID="r-env-1")
    assert res.returncode == 0, res.stderr
    assert "/recordings/r-env-1" in res.stdout
    assert "${HIL_RUN_ID" not in res.stdout and "paper_case_a\n" not in res.stdout


@needs_compose
@pytest.mark.parametrize(("scenario", "extra"), [
    ("paper_case_c", {}),
    ("large_hetero_24", {"tick_hz": 250.0, "duration": 3.0, "image": "registry.lab/hil:0.1"}),
])
def test_generated_files_validate(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                  scenario: str, extra: dict) -> None:
    monkeypatch.chdir(ROOT)
    out = tmp_path / "deploy" / f"compose.{scenario}.yaml"
    out.parent.mkdir()
    out.write_text(generate(f"scenarios/{scenario}.toml", str(out), scenario, **extra))
    res = compose_config(out)
    assert res.returncode == 0, res.stderr
    assert str(ROOT / "scenarios" / f"{scenario}.toml") in res.stdout  # resolved mount source


def _opts() -> ComposeOptions:
    return ComposeOptions("../scenarios/paper_case_a.toml", "../keys", "r1", tick_hz=400.0)


def test_one_service_per_node_plus_the_router() -> None:
    doc = compose_dict(5, _opts())
    names = set(doc["services"])
    per_agent = {f"{k}-{i}" for k in ("plant", "gateway", "controller") for i in range(1, 6)}
    assert names == {"router", "recorder", "attacker", *per_agent}
    for name, svc in doc["services"].items():
        assert svc["environment"]["HIL_NODE"] == name  # what the health check asks for
        assert svc["environment"]["HIL_RUN_ID"] == "${HIL_RUN_ID:-r1}"
        assert name == "router" or svc["depends_on"] == {
            "router": {"condition": "service_healthy"}}


def test_each_key_is_mounted_only_where_it_is_used() -> None:
    doc = compose_dict(5, _opts())
    assert doc["secrets"]["agent-3.key"] == {"file": "../keys/agent-3.key"}
    for name, svc in doc["services"].items():
        kind, _, agent = name.partition("-")
        want = [f"agent-{agent}.key"] if kind in ("gateway", "controller") else None
        assert svc.get("secrets") == want, name


def test_node_commands_are_accepted_by_hil_node() -> None:
    """Every node service's command line parses with ``hil node``'s own options."""
    for name, svc in compose_dict(5, _opts())["services"].items():
        cmd = svc["command"]
        if cmd[:3] != ["python", "-m", "hil.cli.node"]:
            continue
        ctx = node_cmd.make_context("node", cmd[3:])
        assert ctx.params["run_id"] == "${HIL_RUN_ID:-r1}" and ctx.params["tick_hz"] == 400.0
        assert ctx.params["connect"] == ("tcp/router:7447",), name
        if name.startswith(("gateway", "controller")):
            assert ctx.params["keys"] == "/run/secrets"


def test_the_recorder_service_leads_the_run_through_hil_run() -> None:
    svc = compose_dict(5, _opts())["services"]["recorder"]
    assert svc["command"][:2] == ["hil", "run"]
    ctx = run_cmd.make_context("run", svc["command"][2:])
    assert ctx.params["only"] == "recorder" and ctx.params["connect"] == ("tcp/router:7447",)
    assert ctx.params["out_dir"] == "/recordings/${HIL_RUN_ID:-r1}"
    assert {"type": "volume", "source": "recordings", "target": "/recordings"} in svc["volumes"]


def test_yaml_writer_matches_json_semantics() -> None:
    """The writer's output means the same data as its input (checked with PyYAML if present)."""
    yaml = pytest.importorskip("yaml", reason="PyYAML is not installed (not a dependency)")
    data = {"a": ["no", "1.0", "7447:7447", "${X:-y}", 'q"uote', "é"], "b": {},
            "c": [{"d": 1, "e": [True, None, 2.5]}, []], "on": {"f": [[1, 2], {"g": "h"}]},
            "key with space": -3}
    assert yaml.safe_load(yamlout.dump(data, "a header\nline two")) == json.loads(
        json.dumps(data))


def test_yaml_writer_refuses_what_it_cannot_write() -> None:
    with pytest.raises(TypeError):
        yamlout.dump({"a": {1, 2}})
    with pytest.raises(ValueError, match="non-finite"):
        yamlout.dump({"a": float("nan")})


def test_cli_writes_what_generate_renders(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from click.testing import CliRunner

    from hil.cli.compose import compose

    monkeypatch.chdir(ROOT)
    out = tmp_path / "c.yaml"
    res = CliRunner().invoke(compose, ["scenarios/paper_case_c.toml", "-o", str(out)])
    assert res.exit_code == 0, res.output
    assert out.read_text() == generate("scenarios/paper_case_c.toml", str(out), "paper_case_c")
    bad = CliRunner().invoke(compose, ["scenarios/paper_case_c.toml", "-o", str(out),
                                       "--run-id", "no spaces"])
    assert bad.exit_code != 0


def test_compose_without_usable_keys_says_what_to_run(tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    from click.testing import CliRunner

    from hil.cli.compose import compose
    from hil.net.keys import generate as generate_keys

    monkeypatch.chdir(ROOT)
    out, keys = tmp_path / "c.yaml", tmp_path / "k"
    args = ["scenarios/paper_case_c.toml", "-o", str(out), "--keys", str(keys)]
    res = CliRunner().invoke(compose, args)
    assert res.exit_code == 0 and out.exists()  # the file is written: keys come later
    assert f"hil keys gen --agents 5 --dir {keys}" in res.stderr and "1..5" in res.stderr
    generate_keys(keys, 5)
    (keys / "agent-3.key").write_text("not hex")
    res = CliRunner().invoke(compose, args)
    assert "agent(s) 3:" in res.stderr
    generate_keys(keys, 5, overwrite=True)
    assert "warning" not in CliRunner().invoke(compose, args).stderr
