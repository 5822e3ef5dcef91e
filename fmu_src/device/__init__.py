"""Talking to an Aero 2: the device side of hardware in the loop (no FMI in it).

:mod:`backend` is the interface every device offers (open, exchange, safe stop),
:mod:`protocol` the UDP wire format of the project's emulator, :mod:`udp` the client of it,
:mod:`quanser` the Quanser SDK backend, and :mod:`pacing` the absolute real-time schedule.
The HIL FMU bundles this package; ``cosim emulator`` serves :mod:`protocol` with the plant
model of :mod:`fmu_src.plant`.
"""
