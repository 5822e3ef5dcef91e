"""Direct, in-process closed-loop simulation of the same code the FMUs run.

It uses the FMUs' step scheme (Gauss-Seidel, controller first: the controller samples the
plant at t_k, its voltages are held over [t_k, t_k + h]), so an FMU co-simulation of the
same scenario agrees with it to round-off. Tests and benchmarks use it as the reference.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .control import IPBSMCController, IPBSMCGains, IPBSMCLaw
from .parameters import PlantParameters
from .plant import initial_state
from .reference import Sinusoid
from .unit import Aero2Unit

COLUMNS = ("time", "theta", "psi", "theta_dot", "psi_dot", "theta_ref", "psi_ref",
           "e_theta", "e_psi", "s_theta", "s_psi", "Vp", "Vy", "dVp", "dVy")


@dataclass
class ClosedLoopCase:
    """Everything one direct closed-loop run needs.

    ``disturbance`` holds (dVp, dVy) in V per communication step, or is None for zero.
    """

    plant: PlantParameters = field(default_factory=PlantParameters)
    model: PlantParameters | None = None
    gains: IPBSMCGains = field(default_factory=IPBSMCGains)
    reference_theta: Sinusoid = field(default_factory=Sinusoid)
    reference_psi: Sinusoid = field(default_factory=Sinusoid)
    duration: float = 20.0
    step: float = 0.002
    x0: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    disturbance: np.ndarray | None = None
    integral_init: str = "surface"
    """How the controller's error integral starts (:class:`IPBSMCController`)."""

    @property
    def steps(self) -> int:
        """Number of communication steps: round(duration / step)."""
        return int(round(self.duration / self.step))


def simulate_closed_loop(case: ClosedLoopCase) -> dict[str, np.ndarray]:
    """Run ``case``; return one array per name of :data:`COLUMNS`, sampled at t_k = k*h.

    Row k (k = 0 .. steps-1) holds the plant measurement at t_k, the references at t_k and
    the controller output computed from them, which is held over [t_k, t_k + h]: every row
    is one complete communication step, as the co-simulation master records it.
    """
    unit = Aero2Unit(case.plant)
    controller = IPBSMCController(IPBSMCLaw(case.model or case.plant, case.gains),
                                  case.integral_init)
    state = initial_state(*case.x0)
    e_int = None
    sample_time = 0.0  # as the plant FMU stamps its samples: the previous one's time + h
    n, h = case.steps, case.step
    rows = np.zeros((n, len(COLUMNS)))
    dist = case.disturbance
    for k in range(n):
        t = k * h
        measured = unit.measure(state, sample_time)
        ref_theta = case.reference_theta.evaluate(t)
        ref_psi = case.reference_psi.evaluate(t)
        if e_int is None:  # the controller starts from the first sample, as the FMU does
            e_int = controller.initial_state(measured, ref_theta, ref_psi)
        out, next_e_int = controller.step(measured, ref_theta, ref_psi, e_int, h)
        d_p, d_y = (dist[k, 0], dist[k, 1]) if dist is not None and k < len(dist) else (0.0, 0.0)
        rows[k] = (t, *measured, ref_theta[0], ref_psi[0], out.e_theta, out.e_psi,
                   out.s_theta, out.s_psi, out.Vp, out.Vy, d_p, d_y)
        state = unit.step(state, t, h, out.Vp, out.Vy, d_p, d_y)
        sample_time = t + h
        e_int = next_e_int
    return {name: rows[:, i] for i, name in enumerate(COLUMNS)}
