"""Hardware in the loop around the master: the ``--hil-*`` options, the emulator
(a virtual Aero 2 on UDP) and the process that starts it, the HIL report."""
