"""Any arm the format accepts plans (issue 10, item 4): a property test over random arms.

For each arm (length 0.2-3 m, payload mass up to 5x the link's, payload inertia up to 1e-2 kg m^2, hub inertia
1e-4..1 kg m^2, 1-6 planning modes, stiffness and density of real links, joint friction, an actuator limit) and a
random move (0.05-1 s, up to +-2 turns, degree 4 n_e + 3 .. + 8), the modes, the plan, its summary (what
`flexsym plan --json` prints) and a short bench run of it (ff+fc+pd, T + 50 ms) raise nothing, and the plan
leaves the planning model at rest: residual modal energy after T <= 1e-12 of its peak during the move, the
measure of tests/test_plan.py, on an exact integration of the continuous modal model (`_mode_run`)."""

import math

import numpy as np
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from scipy.signal import lfilter

from flexsym.bench.laws import make_controller
from flexsym.bench.plant import Bench, simulate
from flexsym.model.arm import Actuator, Arm, Beam, Friction, ModesSpec, Payload, Sensors
from flexsym.model.modal import ModalModel
from flexsym.model.modes import compute_modes
from flexsym.planning.plan import Plan, make_plan, min_degree, summary

STEP_PHASE = 3.0
"""omega_i h of each mode's integration step: 20-point Gauss-Legendre integrates e^(lambda s) tau(t_k + s) over it
to ~(omega h)^40 / 40! = 1e-29 of its size (the polynomial tau is smooth on a step much shorter than T)."""
_GAUSS = np.polynomial.legendre.leggauss(20)


@st.composite
def arms(draw: st.DrawFn) -> Arm:
    """An arm of the issue's ranges, its numbers drawn by numpy from a seed Hypothesis picks: Hypothesis' own
    floats crowd at the ends of their ranges and at 0, 1 and subnormals (in 500 draws its payload inertias gave
    7 arms with Jp > 0.05 rho l^3 and none without an x*); these spread over the ranges. A payload or joint
    friction is absent in a fifth of the arms each, the actuator unlimited in half. The seed is 8 integers:
    Hypothesis keeps one it likes while varying the move, and a single integer gave only 144 distinct arms in
    500 examples (8 integers: 533 in the 700 examples run)."""
    rng = np.random.default_rng(draw(st.lists(st.integers(0, 2**32 - 1), min_size=8, max_size=8)))

    def log_uniform(lo: float, hi: float) -> float:
        return float(np.exp(rng.uniform(math.log(lo), math.log(hi))))

    length = log_uniform(0.2, 3.0)
    rho = log_uniform(0.1, 10.0)  # kg/m: a thin aluminium strip to a steel tube
    EI = log_uniform(0.1, 1e4)  # N m^2
    J0 = log_uniform(1e-4, 1.0)
    Mp = 0.0 if rng.random() < 0.2 else float(rng.uniform(0.0, 5.0 * rho * length))
    Jp = 0.0 if rng.random() < 0.2 else log_uniform(1e-7, 1e-2)
    n = int(rng.integers(1, 7))
    damping = tuple(float(z) for z in rng.uniform(0.0, 0.05, n))
    J = J0 + rho * length**3 / 3 + Jp + Mp * length**2
    friction = Friction() if rng.random() < 0.2 else Friction(log_uniform(1e-3, 0.1) * J, log_uniform(1e-3, 0.1) * J)
    torque_max = math.inf if rng.random() < 0.5 else log_uniform(1.0, 100.0) * J  # a move in 0.1..1 s: ~10-1000 J
    return Arm("random", Beam(length, EI, rho), J0, ModesSpec(n, damping), Payload(Mp, Jp), friction,
               Actuator(torque_max), Sensors(encoder_counts_per_rev=16000))


HEAVY_TIP = Arm("issue 10", Beam(0.32, 30.4, 1.58), 0.0127, ModesSpec(1, (0.01,)), Payload(0.564, 0.00569),
                sensors=Sensors(encoder_counts_per_rev=16000))
"""The arm of the issue, whose plan summary failed on x*."""


def _mode_run(model: ModalModel, plan: Plan, i: int) -> np.ndarray:
    """Modal energy (delta_i'^2 + omega_i^2 delta_i^2)/2 of mode i of eq. (5) under tau_d, at t_k = k h,
    k = 0..steps, integrated exactly step by step (no hold: a minimum-degree plan steps its torque at the ends,
    whose hold error alone leaves ~(omega h)^4 of the energy).

    The modes are decoupled, so each gets its own step (omega_i h = STEP_PHASE): a common grid would need
    millions of steps for the stiff arms. In the mode's eigenbasis the motion is first order, q' = lambda q +
    beta tau, so q_k+1 = e^(lambda h) q_k + beta int_0^h e^(lambda (h - s)) tau(t_k + s) ds; the integral by
    Gauss-Legendre (STEP_PHASE), the recursion by lfilter. The peak is taken at the step ends: the modal energy
    changes little within a step (a free mode's is constant), and a lower peak only makes the test stricter."""
    m = model.modes
    w, z = m.omega[i], m.zeta[i]
    steps = max(20, math.ceil(w * plan.T / STEP_PHASE))
    h = plan.T / steps
    lam, V = np.linalg.eig(np.array([[0.0, 1.0], [-(w**2), -2 * z * w]]))
    k = int(np.argmax(lam.imag))  # the eigenvalue with positive imaginary part; its conjugate mirrors it
    beta = np.linalg.solve(V, np.array([0.0, m.dphi0[i]]))[k]
    s = 0.5 * h * (_GAUSS[0] + 1)
    weights = 0.5 * h * _GAUSS[1] * np.exp(lam[k] * (h - s))
    tau = plan.tau_d((np.arange(steps)[:, None] * h + s).ravel()).reshape(steps, s.size)
    q = lfilter([0.0, 1.0], [1.0, -np.exp(lam[k] * h)], np.r_[beta * (tau @ weights), 0.0])
    x = 2 * np.real(np.outer(q, V[:, k]))  # (delta_i, delta_i')
    return 0.5 * (x[:, 1] ** 2 + (w * x[:, 0]) ** 2)


@settings(max_examples=700, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(arm=arms(), T=st.floats(0.05, 1.0), angle=st.floats(-4 * math.pi, 4 * math.pi),
       extra_degree=st.integers(0, 4))
@example(arm=HEAVY_TIP, T=1.0, angle=math.pi / 2, extra_degree=1)
def test_any_arm_plans(arm, T, angle, extra_degree):
    """Every request drawn is valid, so nothing may refuse it either: an InputError here (a bench refusing a link
    shorter than its strain-gauge positions, found so) fails the test too."""
    modes = compute_modes(arm)
    model = ModalModel(modes)
    plan = make_plan(model, T, angle, 0.0, min_degree(arm.modes.count) + 2 * extra_degree)
    result = summary(plan)
    bench = Bench(arm, modes=arm.modes.count + 1)  # one mode the plan does not know
    run = simulate(bench, make_controller("ff+fc+pd", plan, arm), T + 0.05)
    assert np.all(np.isfinite(modes.omega)) and np.all(np.diff(modes.omega) > 0)
    assert math.isfinite(result["peak_torque"])
    assert np.all(np.isfinite(run.true("theta_c")))
    E = [_mode_run(model, plan, i) for i in range(model.n)]
    peak = max(e.max() for e in E)
    assert sum(e[-1] for e in E) <= 1e-12 * peak, [e[-1] / e.max() for e in E]
