"""The image's pieces that can be checked without Docker: the health check against a real
(in-process) Zenoh router, the warm-up entry, and the Dockerfile's own consistency."""

from __future__ import annotations

import importlib.util
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import sysconfig
import time
import zipfile
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from hil.deploy import health, warm
from hil.net import keyexpr as kx
from hil.net.router import Router
from hil.net.session import free_port, make_config, tcp_endpoint
from tests.conftest import ROOT

DOCKER = ROOT / "docker"


@pytest.fixture
def router() -> Iterator[str]:
    endpoint = tcp_endpoint("127.0.0.1", free_port())
    with Router([endpoint], lowlatency=False):
        yield endpoint


def settled(want: bool, node: str, run_id: str, endpoint: str) -> tuple[bool, str]:
    """The check's answer once a token change has reached the router (within 5 s)."""
    deadline = time.monotonic() + 5.0
    while True:
        got = health.check(node, run_id, endpoint, 0.5)
        if got[0] == want or time.monotonic() > deadline:
            return got
        time.sleep(0.05)


def test_health_follows_the_nodes_liveliness(router: str) -> None:
    assert health.check("router", "r1", router, 1.0)[0]
    assert not health.check("plant-1", "r1", router, 0.5)[0]
    with zenoh.open(make_config("peer", connect=[router], lowlatency=False)) as node:
        token = node.liveliness().declare_token(kx.node_key("r1", "plant-1", "alive"))
        assert settled(True, "plant-1", "r1", router) == (True, "plant-1 is live")
        assert not health.check("plant-1", "other-run", router, 0.5)[0]
        token.undeclare()
        ok, why = settled(False, "plant-1", "r1", router)
    assert not ok and "no liveliness token" in why


def test_health_without_a_router_or_a_node(capsys: pytest.CaptureFixture[str]) -> None:
    dead = tcp_endpoint("127.0.0.1", free_port())
    assert health.main(["--node", "plant-1", "--run-id", "r1", "--connect", dead]) == 1
    assert "cannot reach the router" in capsys.readouterr().out
    assert health.main(["--node", ""]) == 0  # not a node container: nothing to check


def test_warm_needs_a_scenario() -> None:
    assert warm.main([]) == 2


def dockerfile() -> list[tuple[str, str]]:
    """(instruction, arguments) of docker/Dockerfile, continuation lines joined."""
    text = re.sub(r"\\\n", " ", (DOCKER / "Dockerfile").read_text())
    out = []
    for line in text.splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            word, _, rest = line.partition(" ")
            out.append((word.upper(), rest.strip()))
    return out


def test_dockerfile_shape() -> None:
    ins = dockerfile()
    assert ins[0] == ("FROM", "python:3.11-slim")
    users = [a for i, a in ins if i == "USER"]
    assert users and users[-1] not in ("root", "0")
    home = f"/home/{users[-1]}/"
    env = " ".join(a for i, a in ins if i == "ENV")
    assert f"NUMBA_CACHE_DIR={home}" in env
    last_user = max(k for k, (i, _) in enumerate(ins) if i == "USER")
    warm_runs = [k for k, (i, a) in enumerate(ins) if i == "RUN" and "hil.deploy.warm" in a]
    assert warm_runs and min(warm_runs) > last_user  # caches written as the runtime user
    check = next(a for i, a in ins if i == "HEALTHCHECK")
    module = re.search(r'"-m", "([\w.]+)"', check)
    assert module and importlib.util.find_spec(module.group(1)) is not None


def test_dockerfile_copies_only_what_the_ignore_file_keeps() -> None:
    kept = {line[1:] for line in (DOCKER / "Dockerfile.dockerignore").read_text().splitlines()
            if line.startswith("!")}
    for instr, args in dockerfile():
        if instr != "COPY":
            continue
        *sources, _dest = shlex.split(args)
        for src in sources:
            assert (ROOT / src).exists(), src
            assert src.rstrip("/") in kept, f"{src} is excluded by Dockerfile.dockerignore"
    for scenario in re.findall(r"/opt/hil/(scenarios/\S+\.toml)", (DOCKER / "Dockerfile")
                               .read_text()):
        assert (ROOT / scenario).exists(), scenario


def test_the_images_install_steps_build(tmp_path: Path) -> None:
    """The Dockerfile's two install steps, replayed without Docker: its COPYs into /tmp/src
    and its RUN commands, each ``pip install`` building a wheel instead. The stub must build
    (pyproject's dynamic version, readme and license files must be there), and the real
    wheel must carry the shipped scenarios."""
    src, wheels = tmp_path / "src", tmp_path / "wheels"
    built = []
    for instr, args in dockerfile():
        if instr == "COPY" and args.split()[-1].startswith("/tmp/src"):
            *sources, dest = shlex.split(args)
            target = tmp_path / dest.lstrip("/").removeprefix("tmp/")
            for s in sources:
                if (ROOT / s).is_dir():
                    shutil.copytree(ROOT / s, target, symlinks=True, dirs_exist_ok=True,
                                    ignore=shutil.ignore_patterns("__pycache__"))
                else:
                    target.mkdir(parents=True, exist_ok=True)
                    shutil.copy(ROOT / s, target)
        elif instr == "RUN" and "/tmp/src" in args:
            for step in args.replace("/tmp/src", str(src)).split("&&"):
                words = shlex.split(step)
                if words[:2] == ["pip", "install"]:
                    out = wheels / str(len(built))
                    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w",
                                    str(out), *words[2:]],
                                   check=True, capture_output=True, timeout=120)
                    built.append(next(out.glob("*.whl")))
                elif words[:1] not in (["pip"], ["rm"]):
                    subprocess.run(step, shell=True, check=True, timeout=30)
    assert len(built) == 2, built
    with zipfile.ZipFile(built[1]) as whl:
        names = whl.namelist()
    assert "hil/shipped/paper_case_a.toml" in names and "hil/cli/main.py" in names
    _the_installed_wheel_runs_shipped_scenarios(built[1], tmp_path)


def _the_installed_wheel_runs_shipped_scenarios(wheel: Path, tmp_path: Path) -> None:
    """The wheel, installed (not editable) in a fresh environment that borrows this one's
    dependencies, lists and checks a shipped scenario by name, away from any checkout.

    The dependencies are borrowed with a .pth line naming this interpreter's site-packages
    (``--system-site-packages`` would give the base Python's, not this venv's); the editable
    install of hil there is a .pth file of its own, which a borrowed directory does not run."""
    env_dir, away = tmp_path / "venv", tmp_path / "elsewhere"
    away.mkdir()
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(env_dir)], check=True,
                   timeout=60)
    py = str(env_dir / "bin" / "python")
    own = subprocess.run([py, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                         capture_output=True, text=True, check=True).stdout.strip()
    borrowed = dict.fromkeys(sysconfig.get_path(k) for k in ("purelib", "platlib"))
    (Path(own) / "borrowed.pth").write_text("\n".join(borrowed) + "\n")
    subprocess.run([sys.executable, "-m", "pip", "--python", py, "install", "-q", "--no-deps",
                    str(wheel)], check=True, capture_output=True, timeout=120)

    def hil(*args: str) -> str:
        res = subprocess.run([py, "-m", "hil.cli.main", *args], cwd=away, capture_output=True,
                             text=True, timeout=120)
        assert res.returncode == 0, res.stderr
        return res.stdout

    where = subprocess.run([py, "-c", "import hil; print(hil.__file__)"], cwd=away,
                           capture_output=True, text=True, check=True).stdout
    assert str(env_dir) in where and str(ROOT) not in where  # the wheel, not the checkout
    assert "paper_case_a" in hil("scenarios")
    assert json.loads(hil("check", "paper_case_a", "--json"))["ok"] is True


def test_kernels_are_warmed_once_per_version_of_the_code(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``hil run`` warms the kernel cache before its nodes start, unless this code was
    warmed already; a changed source file (numba's own invalidation) warms it again."""
    from hil.nodes import warm as node_warm

    calls: list[object] = []
    monkeypatch.setenv("HIL_CACHE_DIR", str(tmp_path))
    monkeypatch.delenv("HIL_NO_CACHE", raising=False)
    monkeypatch.setattr(node_warm, "warm_kernels", calls.append)
    assert node_warm.warm_if_cold("sc") and not node_warm.warm_if_cold("sc")  # type: ignore[arg-type]
    source = Path(node_warm.__file__)
    st = source.stat()
    try:
        os.utime(source, ns=(st.st_atime_ns, st.st_mtime_ns + 1))
        assert node_warm.warm_if_cold("sc")  # type: ignore[arg-type]
    finally:
        os.utime(source, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert calls == ["sc", "sc"]
