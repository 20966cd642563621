"""Planning: from a model and a move to the nominal torque and the references.

Owns the design output with no zeros (`output`: eqs. (7)-(10)), the rest-to-rest polynomials (`trajectory`), the
plan and its closed-form torque (`plan`: eq. (11)), the optimal-control problems in casadi (`ocp`: bang-coast-bang,
minimum norm, the robust LP), input shapers (`shapers`), robust plans (`robust`) and what only an elastic joint
adds (`joint`).

May import: `flexsym.model`, `flexsym.files`, `flexsym.errors`, `flexsym.paper`. Knows no bench and no study.
"""
