"""Compile the generated folder and load the library with ctypes.

`CompiledTorque.evaluate` runs flexsym_torque_eval_n over arrays; `CompiledTorque.law(plan)` is a TorqueLaw
law(t, theta_c, dtheta_c) -> tau (one C call per tick) that plugs into the controllers of flexsym.bench.controllers
wherever the Python PlanLaw does, with the same `.evaluate` on arrays.
"""

from __future__ import annotations

import ctypes
import json
import os
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flexsym.codegen.expressions import FUNCTION, OUTPUTS, PAYLOAD
from flexsym.codegen.generate import CASADI_NAME, LIBRARY
from flexsym.errors import InputError
from flexsym.planning.plan import Plan

CFLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic")
_DOUBLE_P = ctypes.POINTER(ctypes.c_double)


def compiler() -> str:
    """$CC, else cc or gcc on the PATH."""
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        raise InputError("build: no C compiler found (install gcc or set CC)")
    return cc


def build(folder: str | os.PathLike, flags: tuple[str, ...] = CFLAGS) -> Path:
    """Compile folder's evaluator into folder/libflexsym_torque.so (the Makefile's rule, without make)."""
    folder = Path(folder)
    cmd = [compiler(), *flags, "-fPIC", "-shared", "-o", LIBRARY, f"{FUNCTION}.c", f"{CASADI_NAME}.c", "-lm"]
    done = subprocess.run(cmd, cwd=folder, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed in {folder}:\n{done.stderr}")
    return folder / LIBRARY


@dataclass(frozen=True)
class TorqueEval:
    """Outputs of flexsym_torque_eval over arrays (shape of the broadcast inputs)."""

    tau: np.ndarray  #: command after saturation, N m
    tau_ff: np.ndarray  #: tau_d + tau_F,d, N m
    theta_c_ref: np.ndarray  #: rad
    dtheta_c_ref: np.ndarray  #: rad/s
    status: np.ndarray  #: 0, or the FLEXSYM_* bits of flexsym_torque.h


class CompiledTorque:
    """A loaded libflexsym_torque.so; `.info` is its baked-in data (flexsym_torque_info)."""

    def __init__(self, library: str | os.PathLike):
        self.path = Path(library)
        try:
            lib = ctypes.CDLL(str(self.path.resolve()))
        except OSError as exc:
            raise InputError(f"{self.path}: cannot load the compiled evaluator ({exc})") from None
        lib.flexsym_torque_info.restype = ctypes.c_char_p
        self.info: dict = json.loads(lib.flexsym_torque_info().decode())
        self.inputs: tuple[str, ...] = tuple(self.info["inputs"])  #: the entry point's arguments (Mp if scheduled)
        lib.flexsym_torque_eval.argtypes = [ctypes.c_double] * len(self.inputs) + [_DOUBLE_P]
        lib.flexsym_torque_eval.restype = ctypes.c_int
        lib.flexsym_torque_eval_n.argtypes = [ctypes.c_size_t, _DOUBLE_P, _DOUBLE_P, ctypes.POINTER(ctypes.c_int)]
        lib.flexsym_torque_eval_n.restype = ctypes.c_size_t
        self._lib = lib

    @property
    def scheduled(self) -> bool:
        return PAYLOAD in self.inputs

    def eval1(self, *args: float) -> tuple[tuple[float, float, float, float], int]:
        """One call of `flexsym_torque_eval(*args)` (the arguments of `.inputs`): ((tau, tau_ff, theta_c_ref,
        dtheta_c_ref), status)."""
        if len(args) != len(self.inputs):
            raise TypeError(f"eval1 takes {len(self.inputs)} arguments ({', '.join(self.inputs)}), got {len(args)}")
        out = (ctypes.c_double * len(OUTPUTS))()
        status = self._lib.flexsym_torque_eval(*args, out)
        return (out[0], out[1], out[2], out[3]), status

    def evaluate(self, *args) -> TorqueEval:
        """flexsym_torque_eval on broadcast arrays, one per argument of `.inputs` (one C loop, no Python per
        sample)."""
        if len(args) != len(self.inputs):
            raise TypeError(f"evaluate takes {len(self.inputs)} arrays ({', '.join(self.inputs)}), got {len(args)}")
        parts = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in args))
        shape = parts[0].shape
        inp = np.ascontiguousarray(np.stack([p.ravel() for p in parts], axis=1))
        n = inp.shape[0]
        out = np.empty((n, len(OUTPUTS)))
        status = np.empty(n, dtype=np.intc)
        self._lib.flexsym_torque_eval_n(n, inp.ctypes.data_as(_DOUBLE_P), out.ctypes.data_as(_DOUBLE_P),
                                        status.ctypes.data_as(ctypes.POINTER(ctypes.c_int)))
        cols = [out[:, k].reshape(shape) for k in range(len(OUTPUTS))]
        return TorqueEval(*cols, status.reshape(shape))

    def law(self, plan: Plan) -> CompiledLaw:
        """The TorqueLaw of plan's motion; refused if the library was built for another model, degree or shape
        (a RobustPlan needs the robust evaluator of its shape, a Plan the plain one). A scheduled library takes the
        payload of the plan's arm (e.g. a `PlanFamily.at` plan) and refuses one outside its range; the modes are
        then compared only by count and arm name (they vary with the payload)."""
        i, m = self.info, plan.model.modes
        same = (i["modes"] == plan.model.n and i["degree"] == plan.degree
                and tuple(i.get("shape", ())) == tuple(getattr(plan, "shape", ())))
        if self.scheduled:
            lo, hi = i["payload"]["range"]
            mp = m.arm.payload.Mp
            same = same and i["arm"] == m.arm.name
            if same and not lo <= mp <= hi:
                raise InputError(f"{self.path}: scheduled for payloads {lo:g} to {hi:g} kg, not {mp:g} kg")
        else:
            same = (same and np.allclose(i["frequencies_hz"], m.frequencies_hz, rtol=1e-12, atol=0)
                    and np.allclose(i["zeta"], m.zeta, rtol=1e-12, atol=0)
                    and np.allclose(i["dphi0"], m.dphi0, rtol=1e-12, atol=0))
        if not same:
            raise InputError(f"{self.path}: built for {i['arm']} with {i['modes']} modes and degree {i['degree']}, "
                             f"not for this plan ({m.arm.name}, {plan.model.n} modes, degree {plan.degree})")
        motion = (plan.theta_i, plan.theta_f, plan.T) + ((m.arm.payload.Mp,) if self.scheduled else ())
        return CompiledLaw(self, *motion)


@dataclass(frozen=True)
class CompiledLaw:
    """TorqueLaw of one motion evaluated by the compiled C: law(t, theta_c, dtheta_c) -> tau (N m)."""

    evaluator: CompiledTorque
    theta_i: float  #: rad
    theta_f: float  #: rad
    T: float  #: s
    mp: float | None = None  #: payload mass, kg (a scheduled evaluator's argument)

    @property
    def _motion(self) -> tuple[float, ...]:
        return (self.theta_i, self.theta_f, self.T) + (() if self.mp is None else (self.mp,))

    def __call__(self, t: float, theta_c: float, dtheta_c: float) -> float:
        (tau, _, _, _), _ = self.evaluator.eval1(t, *self._motion, theta_c, dtheta_c)
        return tau

    def evaluate(self, t, theta_c, dtheta_c) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(tau, tau_ff, theta_c_ref, dtheta_c_ref) on arrays, as PlanLaw.evaluate."""
        e = self.evaluator.evaluate(t, *self._motion, theta_c, dtheta_c)
        return e.tau, e.tau_ff, e.theta_c_ref, e.dtheta_c_ref


def load(library: str | os.PathLike) -> CompiledTorque:
    return CompiledTorque(library)
