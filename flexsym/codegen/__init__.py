"""C code generation of the 4 kHz torque law: casadi expressions, the C99 folder, the ctypes loader.

    spec = spec_from_arm(preset("dma").with_modes(3), degree=19)     # what is baked in
    generate(spec, "out/torque")                                      # the C folder (README.md inside)
    law = load(build("out/torque")).law(plan)                         # a TorqueLaw running the compiled C

May import: `flexsym.model`, `flexsym.planning`, `flexsym.bench`, `flexsym.files`. Only the API and the command
line import it (it loads casadi).
"""

from flexsym.codegen.expressions import (
    FUNCTION,
    INPUTS,
    OUTPUTS,
    TorqueSpec,
    dynamics,
    frequency_response,
    robust_spec,
    scheduled_spec,
    spec_from_arm,
    torque_function,
)
from flexsym.codegen.generate import LIBRARY, Generated, generate
from flexsym.codegen.loader import CompiledLaw, CompiledTorque, TorqueEval, build, load

__all__ = ["FUNCTION", "INPUTS", "LIBRARY", "OUTPUTS", "CompiledLaw", "CompiledTorque", "Generated",
           "TorqueEval", "TorqueSpec", "build", "dynamics", "frequency_response", "generate", "load", "robust_spec",
           "scheduled_spec", "spec_from_arm", "torque_function"]
