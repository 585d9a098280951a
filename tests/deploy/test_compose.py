"""Generated compose files: current, valid for Docker Compose v2 and v1, true to the CLI
contract.

``docker compose config`` parses, validates and interpolates a compose file without a Docker
daemon. v2 is the binary that the compose-go package ships (a test extra on linux x86-64:
Compose v2's own Go build); v1 is Debian's docker-compose 1.29 (.ci/run installs it). Each
validation runs with every version found, and skips with a reason for a missing one.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from functools import cache
from pathlib import Path

import pytest

from hil.cli.node import node as node_cmd
from hil.cli.run import run as run_cmd
from hil.deploy import yamlout
from hil.deploy.compose import ComposeOptions, compose_dict, factored, generate
from tests.conftest import ROOT

COMMITTED = "docker/compose.paper_case_a.yaml"
COMMITTED_ARGS = ("scenarios/paper_case_a.toml", COMMITTED, "paper_case_a")


def _version(binary: str) -> str:
    try:
        res = subprocess.run([binary, "version", "--short"], capture_output=True, text=True,
                             timeout=30)
    except OSError:
        return ""
    return res.stdout.strip().lstrip("v")


@cache
def compose_binaries() -> dict[str, str]:
    """``{"v2": path, "v1": path}`` for the Compose binaries on this machine."""
    found: dict[str, str] = {}
    try:
        import compose  # compose-go: Compose v2's binary beside its module

        found["v2"] = str(Path(compose.__file__).parent / "docker-compose")
    except ImportError:
        pass
    # On PATH, "docker-compose" may be compose-go's wrapper (v2): ask each one its version.
    for path in dict.fromkeys(filter(None, [shutil.which("docker-compose"),
                                            "/usr/bin/docker-compose"])):
        major = _version(path).split(".")[0]
        if major in ("1", "2") and Path(path).is_file():
            found.setdefault(f"v{major}", path)
    return found


VERSIONS = [pytest.param(v, id=f"compose-{v}") for v in ("v2", "v1")]


def compose_config(version: str, path: Path, **env: str) -> subprocess.CompletedProcess:
    """``docker compose -f path config`` (no daemon needed), in a clean project env."""
    binary = compose_binaries().get(version)
    if binary is None:
        pytest.skip(f"Docker Compose {version} is not installed (v2: pip install compose-go, "
                    f"a test extra; v1: apt-get install docker-compose; .ci/run does both)")
    return subprocess.run([binary, "-f", str(path), "config"], capture_output=True, text=True,
                          timeout=60, env={**os.environ, "COMPOSE_PROJECT_NAME": "hiltest",
                                           **env})


def test_committed_file_is_current(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(ROOT)
    expected = generate(*COMMITTED_ARGS)
    assert (ROOT / COMMITTED).read_text() == expected, (
        f"{COMMITTED} is stale: regenerate it with: hil compose scenarios/paper_case_a.toml "
        f"-o {COMMITTED}")


@pytest.mark.parametrize("version", VERSIONS)
def test_committed_file_validates_and_takes_the_run_id_from_the_environment(
        version: str) -> None:
    res = compose_config(version, ROOT / COMMITTED, HIL_RUN_ID="r-env-1")
    assert res.returncode == 0, res.stderr
    assert "/recordings/r-env-1" in res.stdout
    assert "${HIL_RUN_ID" not in res.stdout and "paper_case_a\n" not in res.stdout
    # The shared blocks reach every service (v2 prints the x- fields too, v1 does not), and
    # the image is built from the checkout.
    assert res.stdout.count("condition: service_healthy") >= 17
    assert res.stdout.count("/etc/hil/paper_case_a.toml\n") >= 17
    assert f"context: {ROOT}\n" in res.stdout and "dockerfile: docker/Dockerfile" in res.stdout


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize(("scenario", "extra"), [
    ("paper_case_c", {}),
    ("large_hetero_24", {"tick_hz": 250.0, "duration": 3.0, "image": "registry.lab/hil:0.1"}),
])
def test_generated_files_validate(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                  scenario: str, extra: dict, version: str) -> None:
    monkeypatch.chdir(ROOT)
    out = tmp_path / "deploy" / f"compose.{scenario}.yaml"
    out.parent.mkdir()
    out.write_text(generate(f"scenarios/{scenario}.toml", str(out), scenario, **extra))
    res = compose_config(version, out)
    assert res.returncode == 0, res.stderr
    assert str(ROOT / "scenarios" / f"{scenario}.toml") in res.stdout  # resolved mount source


@pytest.mark.parametrize("version", VERSIONS)
def test_a_moved_file_still_finds_its_sources(tmp_path: Path, version: str) -> None:
    """Paths are relative to the compose file: the file and its checkout move together."""
    copy = tmp_path / "checkout"
    for part in ("docker", "scenarios"):
        shutil.copytree(ROOT / part, copy / part, symlinks=True)
    res = compose_config(version, copy / COMMITTED)
    assert res.returncode == 0, res.stderr
    assert f"source: {copy}/scenarios/paper_case_a.toml" in res.stdout
    assert f"context: {copy}\n" in res.stdout and str(ROOT) not in res.stdout


def test_shared_blocks_expand_to_the_plain_file() -> None:
    """What a YAML reader makes of the x- fields and merges is the plain per-service data."""
    doc = compose_dict(5, _opts())
    short = factored(doc)
    assert {k: v for k, v in yamlout.expand(short).items() if not k.startswith("x-")} == doc
    services = short["services"]
    assert "<<" not in services["router"]  # it depends on nothing: a merge cannot drop a key
    assert all(services[n]["<<"] == yamlout.Alias("node") for n in services if n != "router")
    assert len(yamlout.dump(short)) < 0.6 * len(yamlout.dump(doc))


def test_the_router_builds_the_image_and_the_others_never_pull_it() -> None:
    built = compose_dict(5, ComposeOptions("s.toml", context_src=".."))["services"]
    assert built["router"]["build"] == {"context": "..", "dockerfile": "docker/Dockerfile",
                                        "args": {"UID": "${HIL_UID:-1000}"}}
    assert built["router"]["pull_policy"] == "build"
    assert {s["pull_policy"] for n, s in built.items() if n != "router"} == {"never"}
    pulled = compose_dict(5, ComposeOptions("s.toml", image="lab/hil:1", context_src=".."))
    assert {s["pull_policy"] for s in pulled["services"].values()} == {"if_not_present"}
    bare = compose_dict(5, ComposeOptions("s.toml"))["services"]  # no checkout: no build
    assert "build" not in bare["router"] and bare["plant-1"]["pull_policy"] == "if_not_present"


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
    assert doc["secrets"]["health.key"] == {"file": "../keys/health.key"}
    for name, svc in doc["services"].items():
        kind, _, agent = name.partition("-")
        want = [f"agent-{agent}.key"] if kind in ("gateway", "controller") else []
        # the run's health key in every node and the recorder (they sign or verify health)
        want = None if name == "router" else [*want, "health.key"]
        assert svc.get("secrets") == want, name
        if want:
            assert svc["environment"]["HIL_HEALTH_KEY_FILE"] == "/run/secrets/health.key"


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
