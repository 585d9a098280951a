"""A docker compose file for one scenario: one service per node process, plus the router.

The services do exactly what ``hil run`` does on one host, split into containers:

* ``router``: ``python -m hil.net.router`` on ``tcp/0.0.0.0:7447`` (published on the
  host's loopback only, so that ``hil attack --connect tcp/127.0.0.1:7447`` works from the
  host and nothing is exposed beyond it);
* ``plant-<i>``, ``gateway-<i>``, ``controller-<i>``, ``attacker``: one ``python -m
  hil.cli.node KIND ...`` each, with the command line of hil.runtime.plan (the contract
  the supervisor uses), joined to ``tcp/router:7447``;
* ``recorder``: ``hil run --only recorder --connect tcp/router:7447``. The runtime's rule is
  that the host running the recorder leads: it waits for every node of the scenario to be
  live, sends the start message, and writes ``summary.json`` next to ``run.mcap``. So this
  one service is both the recorder and the supervisor, and its exit ends the run.

Key files are compose secrets, each mounted only where it is used (agent i's key in
gateway-i and controller-i, as ``/run/secrets/agent-<i>.key``, the layout ``--keys``
expects; the run's health key ``health.key``, from ``hil keys health``, in every node and
the recorder, named by ``HIL_HEALTH_KEY_FILE``: hil.net.healthauth); the scenario file is a
read-only bind mount in every service (every process must read the same file: nodes refuse
a start message whose digest differs); recordings go to the named volume ``recordings``.
The run id is ``${HIL_RUN_ID:-<default>}``, substituted by compose in every service's
command and environment, so ``HIL_RUN_ID=r2 docker-compose up``
starts a fresh run without regenerating the file.

The image: the router service builds it from docker/Dockerfile (``build:``, with the
repository root as context), so ``docker compose up`` on a fresh host builds instead of
trying to pull ``hil:latest`` from a registry; the other services use the image it built
(``pull_policy: never``). With ``--image`` naming a registry's image, every service pulls
it when missing and the router can still build it.

Relative paths are relative to the compose file's directory (compose's own rule), so the
generator takes them already relative (see ``relative_source``). The blocks the services
share are written once, as ``x-`` extension fields merged into each service (``factored``).
"""

from __future__ import annotations

import json
import os
from collections import Counter
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

from hil.deploy import yamlout
from hil.deploy.yamlout import MERGE, Alias, Anchor
from hil.net.healthauth import KEY_ENV
from hil.net.healthauth import KEY_FILE as HEALTH_KEY
from hil.net.keys import key_path
from hil.nodes.options import KEYED, NodeArgs
from hil.runtime.plan import NodeSpec, plan
from hil.runtime.procs import CHILD_ENV

ROUTER = "router"
ROUTER_PORT = 7447
ROUTER_ENDPOINT = f"tcp/{ROUTER}:{ROUTER_PORT}"
DEFAULT_IMAGE = "hil:latest"
SCENARIO_DIR = PurePosixPath("/etc/hil")
SECRETS_DIR = "/run/secrets"
RECORDINGS = "/recordings"
HEALTHCHECK = ["CMD", "python", "-m", "hil.deploy.health"]
DOCKERFILE = "docker/Dockerfile"  # relative to the build context, the repository root


@dataclass(frozen=True)
class ComposeOptions:
    """What the generated file depends on besides the scenario.

    ``scenario_src`` and ``keys_src`` are paths as compose resolves them: relative to the
    directory of the compose file (or absolute).
    """

    scenario_src: str
    keys_src: str = "../keys"
    run_id: str = "run"
    image: str = DEFAULT_IMAGE
    tick_hz: float | None = None
    duration: float | None = None
    #: The build context (the repository root, which holds docker/Dockerfile) as compose
    #: resolves it; None: no ``build:`` section (the image must exist or be pulled).
    context_src: str | None = None

    @property
    def local_image(self) -> bool:
        """True when the image is one only a build makes (the default, local tag)."""
        return self.image == DEFAULT_IMAGE

    @property
    def run_id_ref(self) -> str:
        """The run id as compose interpolates it (overridable from the environment)."""
        return f"${{HIL_RUN_ID:-{self.run_id}}}"

    @property
    def scenario_target(self) -> str:
        return str(SCENARIO_DIR / PurePosixPath(self.scenario_src).name)


def relative_source(path: str | os.PathLike[str], compose_file: str | os.PathLike[str]) -> str:
    """``path`` as written in a compose file at ``compose_file`` (relative to its folder)."""
    base = Path(compose_file).resolve().parent
    rel = os.path.relpath(Path(path).resolve(), base)
    return rel if rel.startswith("..") or rel == "." else f"./{rel}"


#: The highest SCHED_FIFO priority a node asks for with --realtime (plants 30; every kind
#: asks: the paced plants and controllers, and the Zenoh threads of the others).
RTPRIO = 30


def _service(opts: ComposeOptions, name: str, command: list[str], *, wait_router: bool = True,
             secrets: list[str] | None = None) -> dict:
    """The parts every service shares; ``HIL_NODE`` names the node whose liveliness the
    image's health check (hil.deploy.health) asks the router about."""
    svc: dict[str, object] = {
        "image": opts.image,
        # A local tag is built by the router service: never pulled (no registry has it).
        "pull_policy": "never" if opts.local_image and opts.context_src else "if_not_present",
        "init": True,  # reaps whatever a node leaves behind; signals reach the node
        "hostname": name,
        "environment": {"HIL_RUN_ID": opts.run_id_ref, "HIL_NODE": name,
                        "HIL_CONNECT": ROUTER_ENDPOINT, **CHILD_ENV},
        "command": command,
        "volumes": [{"type": "bind", "source": opts.scenario_src,
                     "target": opts.scenario_target, "read_only": True}],
    }
    if wait_router:  # every service but the router signs or verifies health
        svc["environment"][KEY_ENV] = f"{SECRETS_DIR}/{HEALTH_KEY}"  # type: ignore[index]
        secrets = [*(secrets or []), HEALTH_KEY]
    if secrets:
        svc["secrets"] = secrets
    if wait_router:
        svc["depends_on"] = {ROUTER: {"condition": "service_healthy"}}
    return svc


def router_service(opts: ComposeOptions) -> dict:
    """The run's Zenoh router; QoS transport, as the nodes' default (they must match)."""
    cmd = ["python", "-m", "hil.net.router", "--listen", f"tcp/0.0.0.0:{ROUTER_PORT}",
           "--no-lowlatency"]
    svc = _service(opts, ROUTER, cmd, wait_router=False)
    if opts.context_src is not None:
        # Built here once; "build" rebuilds on each `up` (layer cache: seconds) so that the
        # image follows the checkout, and never asks a registry for the local tag.
        # UID: the image user's uid, which must be able to read the mounted key files.
        svc["build"] = {"context": opts.context_src, "dockerfile": DOCKERFILE,
                        "args": {"UID": "${HIL_UID:-1000}"}}
        svc["pull_policy"] = "build" if opts.local_image else "if_not_present"
    # The image's health check, polled faster: every other service waits for this one.
    svc["healthcheck"] = {"test": HEALTHCHECK, "interval": "2s", "timeout": "5s",
                          "retries": 3, "start_period": "30s"}
    svc["ports"] = [f"127.0.0.1:{ROUTER_PORT}:{ROUTER_PORT}"]
    return svc


def node_service(opts: ComposeOptions, spec: NodeSpec) -> dict:
    """One node process, with the supervisor's own command line for it."""
    keyed = spec.kind in KEYED
    node = NodeArgs("", opts.scenario_target, opts.run_id_ref, connect=(ROUTER_ENDPOINT,),
                    keys=SECRETS_DIR, tick_hz=opts.tick_hz, realtime=True)
    argv = ["python", "-m", "hil.cli.node", *node.for_node(spec.kind, spec.agent).argv()]
    secrets = [key_path("", spec.agent).name] if keyed and spec.agent else None
    svc = _service(opts, spec.name, argv, secrets=secrets)
    # SCHED_FIFO for the image's non-root user: RLIMIT_RTPRIO allows it without
    # CAP_SYS_NICE (sched(7)); refused anyway, the node says so and runs normally.
    svc["ulimits"] = {"rtprio": RTPRIO}
    return svc


def leader_service(opts: ComposeOptions) -> dict:
    """The recorder, started by ``hil run --only recorder``: it leads the run (see above)."""
    out = f"{RECORDINGS}/{opts.run_id_ref}"
    cmd = ["hil", "run", opts.scenario_target, "--only", "recorder", "--connect",
           ROUTER_ENDPOINT, "--run-id", opts.run_id_ref, "-o", out]
    if opts.tick_hz is not None:
        cmd += ["--tick-hz", repr(opts.tick_hz)]
    if opts.duration is not None:
        cmd += ["--duration", repr(opts.duration)]
    svc = _service(opts, "recorder", cmd)
    svc["volumes"] = [*svc["volumes"], {"type": "volume", "source": "recordings",
                                        "target": RECORDINGS}]
    svc["stop_grace_period"] = "60s"  # the recorder writes its backlog before it exits
    return svc


def compose_dict(n: int, opts: ComposeOptions) -> dict:
    """The compose file of a scenario with ``n`` agents, as plain data."""
    services = {ROUTER: router_service(opts), "recorder": leader_service(opts)}
    for spec in plan(n):
        if spec.kind != "recorder":
            services[spec.name] = node_service(opts, spec)
    secrets = {name: {"file": f"{opts.keys_src}/{name}"}
               for name in [key_path("", i).name for i in range(1, n + 1)] + [HEALTH_KEY]}
    return {"services": services, "secrets": secrets, "volumes": {"recordings": {}}}


def factored(doc: dict) -> dict:
    """``doc`` with what its services share written once (``yamlout.expand`` gives ``doc``).

    ``x-environment``: the variables every service has alike, merged into each service's
    environment. ``x-node``: for each key (other than the environment) that every
    non-router service has, the value most of them share, merged into each service that
    has every one of those keys (a service with another value overrides it: the
    recorder's volumes); the router, which depends on nothing, is written in full, since a
    merge cannot remove a key.
    """
    services: dict[str, dict] = doc["services"]
    every = list(services.values())
    nodes = [svc for name, svc in services.items() if name != ROUTER]
    env = {k: v for k, v in every[0]["environment"].items()
           if all(svc["environment"].get(k) == v for svc in every)}
    base = {}
    for k in nodes[0].keys() - {"environment"}:
        if all(k in svc for svc in nodes):
            value, count = Counter(json.dumps(svc[k]) for svc in nodes).most_common(1)[0]
            if count > 1:
                base[k] = json.loads(value)
    base = {k: base[k] for k in nodes[0] if k in base}  # the services' own key order
    out = {}
    for name, svc in services.items():
        merge = base.keys() <= svc.keys()
        own = {k: v for k, v in svc.items() if not (merge and k in base and v == base[k])}
        own["environment"] = {MERGE: Alias("environment"),
                              **{k: v for k, v in svc["environment"].items() if k not in env}}
        out[name] = {MERGE: Alias("node"), **own} if merge else own
    return {"x-environment": Anchor("environment", env), "x-node": Anchor("node", base),
            **doc, "services": out}


def header(command: str, opts: ComposeOptions) -> str:
    """The comment on top of a generated file: how it was made and how to use it."""
    build = ("The router service builds the image from the repository (docker/Dockerfile).\n"
             if opts.context_src is not None else
             "Build the image first, from the repository root:\n"
             f"  docker build -f {DOCKERFILE} -t {opts.image} .\n")
    return (f"Generated by: {command}\n"
            f"Do not edit: regenerate. {build}"
            f"Key files: {opts.keys_src}/agent-<i>.key, relative to this file (hil keys gen),\n"
            f"and {opts.keys_src}/{HEALTH_KEY} (hil keys health: a fresh one for each run).\n"
            "Run: HIL_RUN_ID=r1 docker compose -f THIS_FILE up --detach; the run is over\n"
            "when the recorder service has exited (docker compose ps); then docker compose down.\n")


def render(n: int, opts: ComposeOptions, command: str) -> str:
    """The compose file's text (YAML), headed by the command that made it."""
    return yamlout.dump(factored(compose_dict(n, opts)), header(command, opts))


def find_context(start: str | os.PathLike[str] = ".") -> Path | None:
    """The build context: the repository root holding docker/Dockerfile, looked for in
    ``start`` and its parents; None outside a checkout (an installed wheel has none)."""
    here = Path(start).resolve()
    return next((d for d in (here, *here.parents) if (d / DOCKERFILE).is_file()), None)


def generate(scenario: str, out_file: str, run_id: str, image: str = DEFAULT_IMAGE,
             keys_dir: str = "keys", tick_hz: float | None = None,
             duration: float | None = None, context: str | None = None) -> str:
    """The text of ``out_file`` for ``scenario`` (what ``hil compose`` writes).

    Paths are taken as given (relative to the working directory) and written relative to
    ``out_file``'s folder; the header repeats the command line, so the file says how to
    regenerate it. ``context``: the build context (default: the checkout around the
    working directory, if any).
    """
    from hil.scenario import load_scenario

    sc = load_scenario(scenario)
    ctx = context if context is not None else find_context()
    opts = ComposeOptions(relative_source(scenario, out_file),
                          relative_source(keys_dir, out_file), run_id, image, tick_hz, duration,
                          relative_source(ctx, out_file) if ctx is not None else None)
    command = " ".join(["hil compose", scenario, "-o", out_file, "--run-id", run_id,
                        *(["--image", image] if image != DEFAULT_IMAGE else []),
                        *(["--keys", keys_dir] if keys_dir != "keys" else []),
                        *(["--tick-hz", f"{tick_hz:g}"] if tick_hz is not None else []),
                        *(["--duration", f"{duration:g}"] if duration is not None else []),
                        *(["--context", context] if context is not None else [])])
    return render(sc.n, opts, command)
