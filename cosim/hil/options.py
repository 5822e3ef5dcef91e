"""How a run drives a device in the loop: the ``--hil-*`` options and their check."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from cosim.exceptions import ConfigError


@dataclass(frozen=True)
class HILOptions:
    """How the run drives the device (the ``--hil-*`` options).

    Attributes
    ----------
    backend : str
        ``emulator`` or ``quanser``.
    address : str
        Device address; for the emulator, empty means "start one for this run".
    watchdog_timeout : float
        s; also the started emulator's watchdog.
    deadline_policy : str
        ``soft`` (count misses) or ``hard`` (stop at the first).
    emulator_preset : str
        Parameter set of a started emulator.
    token : str
        The emulator's session secret, hex ("": the one the run's own emulator has, else
        ``$COSIM_EMULATOR_TOKEN`` or the token file of an emulator started by hand).
    """

    backend: str = "emulator"
    address: str = ""
    watchdog_timeout: float = 0.1
    deadline_policy: str = "soft"
    emulator_preset: str = "aero2_hifi"
    token: str = field(default="", repr=False)

    def plant_values(self, address: str, token: str = "") -> dict[str, Any]:
        """Start values of the HIL slave (``token``: the secret of the emulator the run
        started, over :attr:`token`)."""
        return {"backend": self.backend, "address": address,
                "watchdog_timeout": self.watchdog_timeout,
                "deadline_policy": self.deadline_policy, "token": token or self.token}


def check_hil_options(options: HILOptions) -> None:
    """Raise :class:`ConfigError` naming the first bad ``--hil-*`` option."""
    if options.backend not in ("emulator", "quanser"):
        raise ConfigError(f"--hil-backend {options.backend!r}: choose emulator or quanser")
    if not options.watchdog_timeout > 0:
        raise ConfigError(f"--hil-watchdog {options.watchdog_timeout}: must be > 0 s")
    if options.deadline_policy not in ("soft", "hard"):
        raise ConfigError(f"--hil-deadline {options.deadline_policy!r}: choose soft or hard")
