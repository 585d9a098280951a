"""Key files: generation with 0600, loading, one-line errors naming the file, and the CLI."""

from __future__ import annotations

import os
import stat
import warnings
from pathlib import Path

import pytest
from click.testing import CliRunner

from hil.cli.keys import keys as keys_cli
from hil.net import keys
from hil.net.keys import KeyFileError, KeyFilePermissionWarning


def mode(p: Path) -> int:
    return stat.S_IMODE(p.stat().st_mode)


def test_generate_writes_private_hex_keys(tmp_path: Path) -> None:
    d = tmp_path / "k"
    paths = keys.generate(d, 3)
    assert paths == [d / f"agent-{i}.key" for i in (1, 2, 3)]
    assert mode(d) == 0o700
    loaded = []
    for p in paths:
        assert mode(p) == 0o600
        text = p.read_text()
        assert len(text) == 65 and text.endswith("\n")
        int(text, 16)
        loaded.append(keys.load_key(d, paths.index(p) + 1))
    assert all(len(k) == 32 for k in loaded)
    assert len(set(loaded)) == 3
    assert not [f for f in d.iterdir() if f.name.startswith(".")]  # no temp files left


def test_generate_refuses_to_overwrite_without_flag(tmp_path: Path) -> None:
    keys.generate(tmp_path, 1)
    before = keys.load_key(tmp_path, 1)
    with pytest.raises(keys.KeyFileExistsError, match=r"agent-1\.key"):
        keys.generate(tmp_path, 2)
    assert not (tmp_path / "agent-2.key").exists()  # all or nothing
    assert keys.load_key(tmp_path, 1) == before


def test_overwrite_replaces_key_and_tightens_mode(tmp_path: Path) -> None:
    (p,) = keys.generate(tmp_path, 1)
    old = keys.load_key(tmp_path, 1)
    p.chmod(0o644)
    keys.generate(tmp_path, 1, overwrite=True)
    assert mode(p) == 0o600
    assert keys.load_key(tmp_path, 1) != old


def _load_error(tmp_path: Path, content: bytes | None) -> str:
    p = tmp_path / "agent-1.key"
    if content is not None:
        fd = os.open(p, os.O_WRONLY | os.O_CREAT, 0o600)
        os.write(fd, content)
        os.close(fd)
    with pytest.raises(KeyFileError) as info:
        keys.load_key(tmp_path, 1)
    msg = str(info.value)
    assert str(p) in msg and "\n" not in msg
    return msg


@pytest.mark.parametrize(("content", "words"), [
    (None, "missing"),
    (b"zz" * 32 + b"\n", "not a hex key"),
    (b"abc\n", "not a hex key"),
    (b"\xff\xfe" * 32, "not a hex key"),
    (b"00" * 31 + b"\n", "31 bytes"),
    (b"", "0 bytes"),
    (b"0" * 10_000, "larger than"),
])
def test_bad_key_files_raise_naming_the_file(tmp_path: Path, content: bytes | None,
                                            words: str) -> None:
    assert words in _load_error(tmp_path, content)


def test_unreadable_key_file(tmp_path: Path) -> None:
    (tmp_path / "agent-1.key").mkdir()  # reading a directory fails even as root
    assert "cannot read" in _load_error(tmp_path, None)


def test_longer_and_uppercase_keys_are_accepted(tmp_path: Path) -> None:
    fd = os.open(tmp_path / "agent-4.key", os.O_WRONLY | os.O_CREAT, 0o600)
    os.write(fd, b"  " + b"AB" * 40 + b"\n")
    os.close(fd)
    assert keys.load_key(tmp_path, 4) == b"\xab" * 40


def test_loose_permissions_warn_but_load(tmp_path: Path) -> None:
    (p,) = keys.generate(tmp_path, 1)
    p.chmod(0o644)
    with pytest.warns(KeyFilePermissionWarning, match=r"agent-1\.key.*0644"):
        assert len(keys.load_key(tmp_path, 1)) == 32
    assert "0644" in (keys.permission_warning(p) or "")
    p.chmod(0o600)
    assert keys.permission_warning(p) is None
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        keys.load_key(tmp_path, 1)


def test_cli_gen_writes_and_refuses_without_force(tmp_path: Path) -> None:
    runner = CliRunner()
    d = tmp_path / "keys"
    first = runner.invoke(keys_cli, ["gen", "--agents", "2", "--dir", str(d)])
    assert first.exit_code == 0
    assert first.output.splitlines() == [f"wrote {d / 'agent-1.key'} (mode 0600)",
                                         f"wrote {d / 'agent-2.key'} (mode 0600)"]
    again = runner.invoke(keys_cli, ["gen", "--agents", "2", "--dir", str(d)])
    assert again.exit_code == 2
    assert again.output.count("\n") == 1 and "--force" in again.output
    assert isinstance(again.exception, SystemExit)  # a clean exit, not an uncaught error
    forced = runner.invoke(keys_cli, ["gen", "--agents", "2", "--dir", str(d), "--force"])
    assert forced.exit_code == 0 and mode(d / "agent-2.key") == 0o600


def test_cli_gen_rejects_zero_agents_in_one_line(tmp_path: Path) -> None:
    res = CliRunner().invoke(keys_cli, ["gen", "--agents", "0", "--dir", str(tmp_path)])
    assert res.exit_code == 2
    assert res.output == "error: --agents must be at least 1, got 0\n"
    assert list(tmp_path.iterdir()) == []
