"""Stand-in for the Quanser SDK's top-level ``quanser`` package (tests only).

No Quanser hardware or SDK exists on the machines that run the tests, and the SDK is not on
PyPI. The tests put ``tests/standins`` at the front of ``sys.path`` so that
``import quanser.hardware`` finds :mod:`quanser.hardware` here instead. Never install this.
"""
