"""The bench: a plan and a law run at the controller's rate on a simulated arm, and what it measures.

Owns the catalogue of effects (`effects`: every perturbation of the plant, the input and the sensors, as data),
the bench's one tick (`kernel`: the plant's exact steps, stick-slip, the controller's arithmetic, the effects read
as data, compiled once), the simulated bench and its runs (`plant`: one, `batch`: many side by side), the
controllers of eqs. (12)-(14) (`controllers`) and the friction compensation of eq. (13) on an augmented arm
(`compensation`), the law table (`laws`: every planner and feedback level, one spelling), the experiment layer
(`experiment`: a move, a bench, a law -> a run and its record) and the figures of merit (`metrics`).

May import: `flexsym.planning`, `flexsym.model`, `flexsym.files`, `flexsym.errors`, `flexsym.paper`. Knows no
study.
"""
