"""The paper core: the blocks of Fig. 2 and their typed records. Pure: no I/O, no MAVLink.

| Fig. 2 block | module |
|---|---|
| PC, position controller (53)-(54) | :mod:`mavctl.core.position_controller` |
| CA1, control allocator 1 (55)-(58) | :mod:`mavctl.core.allocator1` |
| AC, attitude controller (19)-(32) | :mod:`mavctl.core.attitude_controller` |
| CA2, control allocator 2 (62)-(65) | :mod:`mavctl.core.allocator2` |
| Gamma (17)-(18) | :mod:`mavctl.core.effectiveness` |
| the hierarchy at two rates | :mod:`mavctl.core.controller` |

Imports only numpy, piqp and itself (an import-linter contract in pyproject.toml).
"""
