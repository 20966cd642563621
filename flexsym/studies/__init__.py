"""Studies: what a user learns from runs and records.

Owns identification (`identify`: sweeps, FRFs, modal fits, friction), diagnosis (`diagnose`: the residual of a
record traced to the effect the model lacks), the planner comparison (`compare`) and the robustness maps on Dask
(`robustness`).

May import: `flexsym.bench`, `flexsym.planning`, `flexsym.model`, `flexsym.files`, `flexsym.errors`,
`flexsym.paper`. Nothing below it imports a study.
"""
