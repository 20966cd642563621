"""Files: the interfaces between stages that run apart.

Owns the arm file (`armfile`: TOML load/validate/save, the presets in `presets/`), the record
(`record`: flexsym-record/1 CSV), JSON conversion (`serialize`) and whole-or-nothing writes (`atomic`). The formats
are docs/arm-format.md and docs/record-format.md.

May import: `flexsym.model.arm` (the dataclasses it reads into), `flexsym.errors`, `flexsym.paper`. Any
subpackage may import it.
"""
