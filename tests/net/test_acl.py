"""The bus enforces who may publish what: a denied publisher's messages never arrive."""

from __future__ import annotations

import time

import pytest
import zenoh

from hil.net.acl import acl_config, read_credentials, usrpwd, write_credentials
from hil.net.acl import users as acl_users
from hil.net.session import _insert, free_port, make_config

RUN = "acl1"


@pytest.fixture
def bus(tmp_path):
    ep = f"tcp/127.0.0.1:{free_port()}"
    creds = write_credentials(tmp_path / "users.txt", [*acl_users(2), "router"])
    assert (tmp_path / "users.txt").stat().st_mode & 0o777 == 0o600
    assert read_credentials(tmp_path / "users.txt") == creds
    cfg = make_config("router", listen=[ep])
    _insert(cfg, "transport/auth/usrpwd", usrpwd("router", creds["router"],
                                                 tmp_path / "users.txt"))
    _insert(cfg, "access_control", acl_config(RUN, 2))
    router = zenoh.open(cfg)
    opened = [router]

    def client(user: str, password: str | None = None) -> zenoh.Session:
        c = make_config("client", connect=[ep])
        _insert(c, "transport/auth/usrpwd", usrpwd(user, password or creds[user]))
        s = zenoh.open(c)
        opened.append(s)
        return s

    yield client
    for s in reversed(opened):
        s.close()


def _collect(session: zenoh.Session, key: str) -> tuple[list, object]:
    got: list[tuple[str, bytes]] = []
    sub = session.declare_subscriber(key, lambda s: got.append(
        (str(s.key_expr), s.payload.to_bytes())))
    return got, sub


def test_only_the_owner_may_publish_on_an_exclusive_key(bus):
    recorder = bus("recorder")
    got, _sub = _collect(recorder, f"hil/{RUN}/**")
    plant, gateway, controller2 = bus("plant-1"), bus("gateway-1"), bus("controller-2")
    time.sleep(0.3)
    plant.put(f"hil/{RUN}/agent/1/meas", b"forged by plant-1")
    controller2.put(f"hil/{RUN}/agent/1/u", b"forged by controller-2")
    plant.put(f"hil/{RUN}/agent/1/y", b"y from plant-1")
    gateway.put(f"hil/{RUN}/agent/1/meas", b"meas from gateway-1")
    deadline = time.time() + 3
    while len(got) < 2 and time.time() < deadline:
        time.sleep(0.05)
    time.sleep(0.2)
    payloads = sorted(p for _, p in got)
    assert payloads == [b"meas from gateway-1", b"y from plant-1"]


def test_only_the_recorder_sees_the_true_injection(bus):
    recorder, watcher = bus("recorder"), bus("observer")
    rec_got, _a = _collect(recorder, f"hil/{RUN}/truth/**")
    watch_got, _b = _collect(watcher, f"hil/{RUN}/**")
    attacker = bus("attacker")
    time.sleep(0.3)
    attacker.put(f"hil/{RUN}/truth/1/ua", b"ua")
    attacker.put(f"hil/{RUN}/agent/1/uc", b"uc")
    deadline = time.time() + 3
    while (not rec_got or len(watch_got) < 1) and time.time() < deadline:
        time.sleep(0.05)
    time.sleep(0.2)
    assert [p for _, p in rec_got] == [b"ua"]
    assert [p for _, p in watch_got] == [b"uc"]


def test_a_wrong_password_cannot_join(bus):
    with pytest.raises(zenoh.ZError):
        bus("gateway-1", "not-the-password")


def test_a_wildcard_put_cannot_reach_a_key_the_sender_does_not_own(bus):
    """Zenoh matches a rule by inclusion: a deny rule on agent/1/meas would not cover a put
    on agent/*/meas; the whitelist refuses it because no allow rule of the sender covers it."""
    controller = bus("controller-1")
    got, _sub = _collect(controller, f"hil/{RUN}/agent/1/meas")
    attacker, gateway = bus("attacker"), bus("gateway-1")
    time.sleep(0.3)
    for key in ("agent/1/meas", "agent/*/meas", "agent/**", "**"):
        attacker.put(f"hil/{RUN}/{key}", f"forged on {key}".encode())
    gateway.put(f"hil/{RUN}/agent/1/meas", b"meas from gateway-1")
    deadline = time.time() + 3
    while not got and time.time() < deadline:
        time.sleep(0.05)
    time.sleep(0.2)
    assert [p for _, p in got] == [b"meas from gateway-1"]
