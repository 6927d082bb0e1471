"""Where MAV_CMD_PREFLIGHT_STORAGE saves and loads the parameters: the commander's only disk.

The commander never opens a file: it is given a `ParamStorage` (anything with `save(params)`
and `load() -> ParameterServer`, raising OSError or ValueError on failure). `ParamFiles` is
the one the service uses: the gains file and the service file, in the params/ schemas.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from mavctl.autopilot.param_protocol import ParameterServer
from mavctl.model.loader import load_gains, load_service_settings


class ParamStorage(Protocol):
    def save(self, params: ParameterServer) -> None: ...

    def load(self) -> ParameterServer: ...


@dataclass(frozen=True)
class ParamFiles:
    """The parameters as (gains file, service file)."""

    gains_path: Path
    service_path: Path

    def save(self, params: ParameterServer) -> None:
        params.save(self.gains_path, self.service_path)

    def load(self) -> ParameterServer:
        gains = load_gains(self.gains_path)
        return ParameterServer(gains, load_service_settings(self.service_path))


def as_storage(storage: ParamStorage | tuple[Path, Path] | None) -> ParamStorage | None:
    """A storage from a (gains file, service file) pair (how the service gives it) or as is."""
    if isinstance(storage, tuple):
        return ParamFiles(*storage)
    return storage
