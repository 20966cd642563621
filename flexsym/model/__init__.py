"""The model of the arm: what it is and how it moves, before any plan.

Owns the arm's parameters (`arm`: the dataclasses an arm file declares), its modes (`modes`: the characteristic
equation of eq. (2) and the normalised mode shapes, rigid or elastic joint), the modal state space and outputs
(`modal`: eqs. (3), (5), (6), exact ZOH; `coupling`: a joint damper's coupling of the modes), python-control LTI
objects (`lti`) and the symbolic derivation in sympy (`symbolic`).

May import: `flexsym.errors`, `flexsym.paper` and itself. Knows no plan, no bench, no file format.
"""
