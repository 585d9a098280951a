"""Regenerate the shipped scenario files: ``python scenarios/generate.py``.

The paper's cases (Section Sim) with every constant the paper leaves open made explicit, and
one larger heterogeneous scenario on a random strongly connected digraph. Edit a constant
here, regenerate, and commit both.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

HERE = Path(__file__).parent
PAPER_L = [[1, 0, 0, -1, 0], [-1, 1, 0, 0, 0], [0, -1, 1, 0, 0], [0, 0, -1, 2, -1],
           [0, 0, -1, 0, 1]]


def _m(M) -> str:
    return "[" + ", ".join("[" + ", ".join(f"{float(v):.12g}" for v in row) + "]"
                           for row in np.atleast_2d(M)) + "]"


def common(observer: str, detector_form: str = "instantaneous", window: float = 0.05,
           min_attack: float = 1.0, storage: str = "kyp", defense: bool = True) -> str:
    why = "" if defense else (" # off: with a velocity output (a zero at s = 0) and the tick "
                              "of\n                           # command delay, no H makes the "
                              "paper's estimator loop\n                           # stable "
                              "with a usable observer (hil check, docs/design.md note 14)")
    return f"""
[control]
K = 1.0
policy = "hysteresis"      # back to normal once, for release_s, the detector is silent and
release_s = 0.5            # |uahat| is below the agent's derived release level
defense = {str(defense).lower()}{why}

[observer]
{observer}

[trigger]                  # (aux) and (event_cond); c in (0, lambda_min(Q)/2), Q = q I
q = 1.0
c = 0.25
c1 = 1.0
c2 = 1.0
d = 1.0
psi = 100.0                # Lipschitz bound of uahat in (lipsch); Phi = psi t_d ||B||, t_d = tick
                           # epsilon is derived from the detector's resolution (hil check)

[detector]
form = "{detector_form}"   # or "windowed" (dissipation over window_s)
window_s = {window}
storage = "{storage}"          # S = x'Px/2 from the KYP lemma / dissipation LMI
                           # ("identity": the paper's S = x'x/2, literally)
min_attack = {min_attack}         # the detector must see an actuator step of this size ...
detect_within_s = 0.025    # ... within this long: sets the event trigger's resolution

[init]                     # initial states drawn uniformly (Section Sim: [-20, 25])
x_low = -20.0
x_high = 25.0

[network]                  # the actuator hop of hil run (applied by the attacker node)
latency_ms = 0.0
jitter_ms = 0.0
loss = 0.0
watchdog_s = 0.5
failsafe = "zero"
freshness_s = 1.0

[record]
truth_every = 1
status_every = 1
"""


def paper_attacks(agents=(1, 2, 4, 5), start=2.0, stop=5.0) -> str:
    out = []
    for i in agents:
        out.append(f"""
[[attacks]]                # u^a_i = a_i sin(w_i t), a_i in [10, 20], w_i in [0, 10 pi]
agent = {i}
kind = "sine"
amplitude = [10.0, 20.0]
omega = [0.0, {10 * math.pi:.12g}]
start_s = {start}
stop_s = {stop}""")
    return "\n".join(out) + "\n"


def header(name: str, description: str, seed: int = 1, duration: float = 10.0) -> str:
    return f'''name = "{name}"
description = """{description}"""
seed = {seed}
duration_s = {duration}
tick_hz = 1000.0

[graph]                    # Section Sim, Fig. topology: directed, not balanced
laplacian = {_m(PAPER_L)}
'''


def agents_toml(models) -> str:
    return "".join(f"\n[[agents]]\nA = {_m(A)}\nB = {_m(B)}\nC = {_m(C)}\n" for A, B, C in models)


def case_a_models():
    for i in range(1, 6):
        A = i * np.array([[-6, i, 0.5 * i], [i, -9, 0.4 * i], [0.5 * i, 0.4 * i, -9.0]])
        yield A, i * np.array([[0.0], [0.0], [0.5]]), (1 / i) * np.array([[2.0, 0.0, 0.0]])


def oscillators(a22: float):
    A = np.array([[0.0, 1.0], [-1.0, a22]])
    return [(A, np.array([[0.0], [1.0]]), np.array([[0.0, 1.0]]))] * 5


SEARCH = """method = "paper-search"    # H minimises the step-attack estimate error of the exact
kappa = 1.0                # sampled loop, with ||C|| ||Gd H|| <= kappa (hil check)"""
VELOCITY = """method = "paper-search"    # the estimator keeps an eigenvalue at 1: a velocity
kappa = 1.0                # output's zero at s = 0 hides a constant attack"""


def write(name: str, text: str) -> None:
    (HERE / f"{name}.toml").write_text(text)
    print("wrote", HERE / f"{name}.toml")


def large(n: int = 24, seed: int = 20) -> str:
    rng = np.random.default_rng(seed)
    models = []
    for _ in range(n):
        m = int(rng.integers(2, 5))
        S = rng.normal(size=(m, m))
        R = rng.normal(size=(m, m))
        A = (S - S.T) - (R @ R.T + 0.5 * np.eye(m))  # A + A^T < 0
        b = rng.normal(size=(m, 1))
        models.append((A, b, b.T))                      # B = C^T: passive with S = x^T x / 2
    edges = {(i, i % n + 1) for i in range(1, n + 1)}
    while len(edges) < 2 * n:
        j, i = (int(v) for v in rng.integers(1, n + 1, size=2))
        if i != j:
            edges.add((j, i))
    edge_text = "[" + ", ".join(f"[{j}, {i}]" for j, i in sorted(edges)) + "]"
    attacked = sorted(int(v) for v in rng.choice(np.arange(1, n + 1), size=6, replace=False))
    return (f'''name = "large_hetero_{n}"
description = """{n} heterogeneous passive agents (A + A^T < 0, B = C^T, 2 to 4 states) on a
random strongly connected digraph (a directed ring plus {n} random chords); sine attacks on
agents {attacked} over [6, 9] s, once the slower consensus has let the detectors arm."""
seed = 3
duration_s = 12.0
tick_hz = 1000.0

[graph]                    # edges [j, i]: agent i listens to agent j
edges = {edge_text}
''' + common(SEARCH) + agents_toml(models)
            + paper_attacks(attacked, 6.0, 9.0))


def ring_edges(n: int, chords: tuple[tuple[int, int], ...] = ()) -> str:
    """Undirected ring plus undirected chords, as directed edges both ways: balanced."""
    pairs = {(i, i % n + 1) for i in range(1, n + 1)} | set(chords)
    edges = sorted({e for a, b in pairs for e in ((a, b), (b, a))})
    return "[" + ", ".join(f"[{j}, {i}]" for j, i in edges) + "]"


def attack(agent: int, kind: str, start: float, stop: float, **fields: float) -> str:
    body = "".join(f"\n{k} = {v!r}" for k, v in fields.items())
    return f"""
[[attacks]]
agent = {agent}
kind = "{kind}"
start_s = {start}
stop_s = {stop}{body}"""


def mixed_attacks() -> str:
    """A step, a ramp and a sine on three agents, and a second step on the first."""
    return "".join([
        attack(1, "step", 2.0, 3.5, amplitude=4.0),
        attack(1, "step", 6.0, 7.0, amplitude=-3.0),
        attack(3, "ramp", 2.5, 5.0, slope=8.0, amplitude=6.0),
        attack(5, "sine", 3.0, 5.5, amplitude=[3.0, 6.0], omega=[2.0, 12.0],
               phase=[0.0, 6.283185307]),
    ]) + "\n"


def msd_models(n: int = 6, seed: int = 4):
    """Mass-spring-damper agents, force in, velocity out: x = (position, velocity),
    G(s) = s / (m s^2 + c s + k). Passive with the physical energy (k q^2 + m v^2) / 2 as
    storage (P = diag(k, m), P B = C'), not with identity storage; the zero at s = 0 hides a
    constant force once its transient has passed (note 9)."""
    rng = np.random.default_rng(seed)
    for _ in range(n):
        mass, k, c = rng.uniform(0.5, 2.0), rng.uniform(1.0, 6.0), rng.uniform(0.6, 2.0)
        A = np.array([[0.0, 1.0], [-k / mass, -c / mass]])
        yield A, np.array([[0.0], [1.0 / mass]]), np.array([[0.0, 1.0]])


def exact_models(n: int = 6, seed: int = 5):
    """Agents for which every assumption of the paper holds exactly: B = C', A + A' < 0
    (so S = x'x/2 is a storage function), 2 or 3 states; drawn until every transmission
    zero is at least as fast as -8 rad/s (a slow zero is a slow attack estimate,
    hil.core.loop), so that the scenario exercises the defense, not that limitation."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        m = 2 + len(out) % 2
        S, R = rng.normal(size=(m, m)), rng.normal(size=(m, m))
        A = 2.0 * (S - S.T) - (R @ R.T + 2.0 * np.eye(m))
        b = rng.normal(size=(m, 1))
        # the zeros of b'(sI - A)^-1 b (relative degree 1): eig((I - b b'/b'b) A) but the 0
        zeros = np.linalg.eigvals((np.eye(m) - b @ b.T / (b.T @ b).item()) @ A)
        zeros = zeros[np.abs(zeros) > 1e-9]
        if zeros.size and np.max(zeros.real) <= -8.0:
            out.append((A, b, b.T))
    return out


def main() -> None:
    write("paper_case_a", header("paper_case_a", "Section Sim, case A: heterogeneous passive "
          "agents with real poles; sine attacks on agents 1, 2, 4, 5 over [2, 5] s.")
          + common(SEARCH) + agents_toml(case_a_models()) + paper_attacks())
    write("paper_case_b", header("paper_case_b", "Section Sim, case B exactly as printed: "
          "A = [[0, 1], [-1, 1]] has eigenvalues 0.5 +/- 0.866j (unstable, not passive). "
          "hil check fails on it; see paper_case_b_damped.")
          + common(VELOCITY) + agents_toml(oscillators(1.0)) + paper_attacks())
    write("paper_case_b_damped", header("paper_case_b_damped", "Case B corrected: A22 = -1 "
          "(damped oscillators, passive), probably what the paper meant.")
          + common(VELOCITY, defense=False) + agents_toml(oscillators(-1.0))
          + paper_attacks())
    write("paper_case_c", header("paper_case_c", "Section Sim, case C: lossless harmonic "
          "oscillators A = [[0, 1], [-1, 0]] (imaginary poles).")
          + common(VELOCITY, defense=False) + agents_toml(oscillators(0.0))
          + paper_attacks())
    write("paper_undetectable", header("paper_undetectable", "Conclusion, Fig. Attackud: the "
          "agents of case A; agent 2 under a decaying attack a exp(-rate t) sin(w t) over "
          "[0, 10] s, which keeps passivity and is expected to stay undetected.")
          + common(SEARCH) + agents_toml(case_a_models()) + """
[[attacks]]
agent = 2
kind = "decaying"
amplitude = 10.0
omega = 5.0
rate = 1.0
start_s = 0.0
stop_s = 10.0
""")
    write("large_hetero_24", large())
    write("msd_velocity", f'''name = "msd_velocity"
description = """6 mass-spring-damper agents (force in, velocity out) on a balanced ring with
two chords: passive with their physical energy as storage (not with identity storage), a
zero at s = 0 (a constant force is visible only in its transient); step, ramp and sine
attacks."""
seed = 1
duration_s = 9.0
tick_hz = 1000.0

[graph]                    # undirected ring + chords (edges both ways): balanced
edges = {ring_edges(6, ((1, 4), (2, 5)))}
''' + common(VELOCITY, defense=False) + agents_toml(msd_models()) + mixed_attacks())
    write("exact_passive", f'''name = "exact_passive"
description = """6 agents for which the paper's assumptions hold exactly: B = C', A + A' < 0
(identity storage is a storage function), a balanced graph (the eps_o bound applies); step,
ramp and sine attacks."""
seed = 1
duration_s = 9.0
tick_hz = 1000.0

[graph]                    # undirected ring + chords (edges both ways): balanced
edges = {ring_edges(6, ((1, 4), (3, 6)))}
''' + common(SEARCH) + agents_toml(exact_models()) + mixed_attacks())

    write("noisy_exact_passive", f'''name = "noisy_exact_passive"
description = """exact_passive's agents and graph with a noisy, quantised sensor (uniform noise
of bound 0.02 per component, quantum 0.005): hil check states the smallest step detectable
within detect_within_s per agent (12.6-101 at 1 kHz); two steps above it (agents 2 and 5)
and a ramp and a sine below it (agents 3 and 1)."""
seed = 1
duration_s = 9.0
tick_hz = 1000.0

[graph]                    # undirected ring + chords (edges both ways): balanced
edges = {ring_edges(6, ((1, 4), (3, 6)))}

[sensor]                   # the reading is Q(y + w), |w_j| <= bound (hil.core.noise)
noise = "uniform"
bound = 0.02
quantum = 0.005
''' + common(SEARCH) + agents_toml(exact_models()) + "".join([
        attack(2, "step", 2.0, 3.5, amplitude=30.0),
        attack(5, "step", 3.0, 4.5, amplitude=-20.0),
        attack(3, "ramp", 2.5, 5.0, slope=8.0, amplitude=6.0),
        attack(1, "sine", 3.0, 5.5, amplitude=[3.0, 6.0], omega=[2.0, 12.0],
               phase=[0.0, 6.283185307]),
    ]) + "\n")


if __name__ == "__main__":
    main()
