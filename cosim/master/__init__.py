"""The co-simulation master: FMU slaves over FMPy, the system of components and
connections, the algorithms and the step loops (Python and native), the
observers that record a run, Ctrl-C handling, and the runner that ties them."""
