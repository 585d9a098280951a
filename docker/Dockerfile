# syntax=docker/dockerfile:1
# The hil image: every service of a generated compose file (hil compose) runs it.
#
# Build from the repository root; the context is the root, trimmed by
# docker/Dockerfile.dockerignore (BuildKit reads <Dockerfile>.dockerignore), and this file
# copies only pyproject.toml, README.md, hil/ and scenarios/ in any case:
#
#   docker build -f docker/Dockerfile -t hil .
#   docker build -f docker/Dockerfile --build-arg UID=$(id -u) -t hil .
#
# UID: the container user's uid. Compose mounts the key files (mode 0600) from the host, so
# give it the uid of the host user who made them with `hil keys gen`.
FROM python:3.11-slim

ARG UID=1000
ENV PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PYTHONUNBUFFERED=1 \
    MPLBACKEND=Agg

# A non-root user; /recordings is created owned by it, so that a named volume mounted
# there (compose's "recordings") starts out writable by it.
RUN useradd --create-home --uid "${UID}" --shell /usr/sbin/nologin hil \
 && install -d -o hil -g hil /recordings

# Dependencies first, from pyproject.toml alone (a stub package that has only a version):
# this layer is rebuilt only when the dependencies change, not on every change of hil's
# code. constraints.txt pins them to the versions CI tested.
COPY pyproject.toml README.md LICENSE constraints.txt /tmp/src/
RUN mkdir /tmp/src/hil && echo '__version__ = "0"' > /tmp/src/hil/__init__.py \
 && pip install -c /tmp/src/constraints.txt /tmp/src && pip uninstall --yes hil
# The package itself, installed (not editable) into site-packages; the source is removed
# so that nothing imports hil from anywhere else (numba's cache is keyed by file path).
# hil/shipped links to ../scenarios: copied beside it, the wheel carries the scenarios.
COPY hil /tmp/src/hil
COPY scenarios /tmp/src/scenarios
RUN pip install --no-deps /tmp/src && rm -rf /tmp/src
COPY scenarios /opt/hil/scenarios

USER hil
WORKDIR /home/hil
# numba's kernel cache and hil's design cache live in the user's home: warmed here, at
# build time and as this user, so that a node starts in about a second instead of
# compiling for ten (all of a run's containers at once). hil sim compiles the simulator's
# loop; hil.deploy.warm runs each node kind's own warm-up (the kernels as nodes call them).
ENV NUMBA_CACHE_DIR=/home/hil/.cache/numba \
    HIL_CACHE_DIR=/home/hil/.cache/hil
RUN hil sim /opt/hil/scenarios/paper_case_a.toml --duration 0.1 -o /tmp/warm \
 && rm -rf /tmp/warm \
 && python -m hil.deploy.warm /opt/hil/scenarios/paper_case_a.toml \
        /opt/hil/scenarios/paper_case_b_damped.toml /opt/hil/scenarios/paper_case_c.toml

# Healthy = this container's node (HIL_NODE, of run HIL_RUN_ID) holds its liveliness token
# on the router at HIL_CONNECT: it is up, warm, subscribed and reachable (the router: it
# accepts sessions). The compose file sets the three variables.
HEALTHCHECK --interval=10s --timeout=8s --start-period=60s --retries=3 \
    CMD ["python", "-m", "hil.deploy.health"]

CMD ["hil", "--help"]
