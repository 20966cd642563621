"""The joint_stiffness effect (issue 15): a rigid-joint arm file against records of an arm whose joint is elastic.

The effect turns the arm file's rigid joint into the elastic one of flexsym.model.modes (rotor_share of J0 on the motor
side of a spring k); the bench with it is the bench of the equivalent [joint] arm. The diagnosis tries it for every
arm without a [joint] (the 66-cell grid of tests/test_diagnose.py stays diagonal with it)."""

import dataclasses
import math

import numpy as np
import pytest

from flexsym.bench.effects import EFFECTS, parse_effect
from flexsym.bench.experiment import experiment, simulated_record
from flexsym.bench.laws import Move, make_controller
from flexsym.bench.plant import Bench
from flexsym.errors import InputError
from flexsym.files.armfile import preset
from flexsym.model.arm import Joint
from flexsym.model.modal import ModalModel
from flexsym.model.modes import compute_modes
from flexsym.studies.diagnose import diagnose
from flexsym.studies.diagnose.fit import singles

ARM = preset("dma")
MOVES = (Move(theta_f=math.pi, T=2.2), Move(theta_i=math.pi, theta_f=math.pi / 3, T=1.8))


def joint_arm(stiffness: float, share: float):
    return dataclasses.replace(ARM, J0=(1 - share) * ARM.J0, joint=Joint(stiffness, share * ARM.J0))


def test_the_effect_on_the_rigid_arm_is_the_elastic_joint_arm() -> None:
    # one law (planned with the rigid arm), one seed: the bench of the rigid arm with the effect and the bench of
    # the [joint] arm run the same experiment, to rounding; and the spring shows against the rigid bench
    move = MOVES[0]
    law = make_controller(move.controller, move.plan(ModalModel(compute_modes(ARM))), ARM)
    effect = parse_effect("joint_stiffness:stiffness=50,rotor_share=0.5")
    runs = [experiment(bench, law, theta_i=0.0, window=0.5, seed=4).run
            for bench in (Bench(ARM, effects=(effect,)), Bench(joint_arm(50.0, 0.5)), Bench(ARM))]
    for name in ("theta_t", "tip_acc", "theta_c"):
        a, b, rigid = (r.true(name) for r in runs)
        scale = np.max(np.abs(a))
        assert np.max(np.abs(a - b)) <= 1e-9 * scale, name
        assert np.max(np.abs(a - rigid)) > 1e-3 * scale, name  # theta_c: 12 mrad, 30 encoder counts
    np.testing.assert_array_equal(runs[0].stuck, runs[1].stuck)


def test_joint_stiffness_refusals() -> None:
    with pytest.raises(InputError, match=r"': rotor_share=1 is outside \[0.01, 0.99\] -"):
        parse_effect("joint_stiffness:stiffness=50,rotor_share=1")
    with pytest.raises(InputError, match=r"joint_stiffness: the arm file has a \[joint\] already"):
        simulated_record(joint_arm(50.0, 0.5), MOVES[0], (parse_effect("joint_stiffness:stiffness=80"),))
    cands, skipped = singles(ARM)
    assert "joint_stiffness" not in skipped and {c.label for c in cands} >= {
        f"joint_stiffness[rotor_share={v:g}]" for v in (0.2, 0.4, 0.6, 0.8)}
    _, skipped = singles(joint_arm(50.0, 0.5), ["joint_stiffness"])
    assert skipped["joint_stiffness"] == "the arm file has a [joint] already"


@pytest.mark.slow
def test_records_of_an_elastic_joint_against_the_rigid_arm_file() -> None:
    """Two slews of the dma arm with 30 % of its J0 behind a 150 N m/rad spring, diagnosed with the rigid arm file
    and the physical rivals: joint_stiffness with k within 3 % (measured 0.5 %), the rotor's share at a grid value
    next to 0.3, the replay error down 5x or more (measured 11x). From the rigid joint (z = 0) Gauss-Newton stalled
    at k = 7900; it starts at 10 EI/l (95 N m/rad; measured basin 30-300). With the grid, in `make test-slow`
    (run by .ci/run)."""
    recs = [simulated_record(joint_arm(150.0, 0.3), m, seed=i) for i, m in enumerate(MOVES)]
    d = diagnose(recs, ARM, effects=["joint_stiffness", "beam_stiffness", "hub_inertia"], experiment=False)
    assert d.effect == "joint_stiffness", [(f.candidate.label, f.gain) for f in d.ranking.singles[:3]]
    assert abs(d.settings[0].values["stiffness"] / 150.0 - 1) < 0.03
    assert d.settings[0].values["rotor_share"] in (0.2, 0.4)
    assert d.error_after < 0.2 * d.error_before and not d.rejected


@pytest.mark.parametrize("stiffness, share, seen", [(50.0, 0.5, True), (1e3, 0.2, True), (1e4, 0.2, False),
                                                    (2.4e5, 0.2, False), (2.4e5, 0.8, False)])
def test_a_joint_is_seen_by_its_own_mode(stiffness, share, seen) -> None:
    # with 8 modes kept (up to 585 Hz on the dma arm), a joint whose mode is among them is a joint the records can
    # reveal; a stiffer one only lowers the link's modes (by 1e-4 at 1e4 N m/rad, share 0.2), and is refused with
    # the reason. The border against the modes themselves: the 8th frequency of the combined system falls from
    # 585 Hz to 440 Hz (the rigid arm's 7th) when the joint's mode comes in
    reveals = EFFECTS["joint_stiffness"].fit.reveals
    why = reveals(ARM, 8, {"stiffness": stiffness, "rotor_share": share})
    assert (why is None) == seen, why
    if not seen:
        assert f"{stiffness:.3g} N m/rad resonates above the 8 modes" in why
    j = compute_modes(joint_arm(stiffness, share), 8)
    rigid = compute_modes(ARM, 8)
    assert (j.omega[-1] < 0.9 * rigid.omega[-1]) == seen
