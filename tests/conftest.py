"""Shared fixtures: the shipped parameter sets and the FMUs, built once per test session."""
from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

import pytest

# A suite started in the background by a shell without job control inherits SIGINT ignored
# (POSIX), and so would every process it starts: the tests that interrupt a run with it
# would see nothing. Give it its default back (a caught signal is default again after exec).
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

# The helpers module lives next to the tests (tests/ is not a package).
sys.path.insert(0, str(Path(__file__).parent))

from fmu_helpers import BuiltFMU  # noqa: E402
from native_helpers import HOST_SOURCE, compile_c  # noqa: E402
from fmu_src.parameters import load_parameter_set  # noqa: E402


@pytest.fixture(scope="session", autouse=True)
def native_loop_cache(tmp_path_factory):
    """The compiled step loop goes to a session folder, not the user's ~/.cache (the
    subprocesses of the tests inherit it)."""
    os.environ["COSIM_CACHE_DIR"] = str(tmp_path_factory.mktemp("native_loop_cache"))


@pytest.fixture(scope="session")
def paper():
    """Table 1 of the paper as printed (``paper`` set)."""
    return load_parameter_set("paper")


@pytest.fixture(scope="session")
def aero2():
    """The identified Aero 2 (``aero2`` set)."""
    return load_parameter_set("aero2")


@pytest.fixture(scope="session")
def aero2_hifi():
    """The Aero 2 with rotor lag, yaw friction and encoders (``aero2_hifi`` set)."""
    return load_parameter_set("aero2_hifi")


@pytest.fixture(scope="session")
def built_fmus(tmp_path_factory) -> dict[str, BuiltFMU]:
    """Aero2Plant.fmu and IPBSMC.fmu built by :func:`cosim.fmus.build.build_all` into a temporary
    directory, each extracted once (all FMPy instances share the extraction)."""
    from cosim.fmus.build import build_all

    out = tmp_path_factory.mktemp("fmus")
    paths = build_all(out)
    return {name: BuiltFMU.load(path, tmp_path_factory.mktemp(f"{name}_extracted"))
            for name, path in paths.items()}


@pytest.fixture(scope="session")
def fmu_dir(built_fmus) -> Path:
    """The folder of the session's built FMUs (for ``--fmu-dir``)."""
    return built_fmus["IPBSMC"].path.parent


@pytest.fixture(scope="session")
def plant_fmu(built_fmus) -> BuiltFMU:
    """The built Aero2Plant FMU."""
    return built_fmus["Aero2Plant"]


@pytest.fixture(scope="session")
def controller_fmu(built_fmus) -> BuiltFMU:
    """The built IPBSMC FMU."""
    return built_fmus["IPBSMC"]


@pytest.fixture(scope="session")
def host(tmp_path_factory) -> Path:
    """The tests' native FMI host, tests/native_host.c, compiled (no fused multiply-add: its
    t0 + k h rounds as the master's)."""
    return compile_c(HOST_SOURCE, tmp_path_factory.mktemp("host") / "native_host", "-O2",
                    "-ffp-contract=off", "-pthread")


STANDINS = Path(__file__).parent / "standins"
"""Stand-ins for what cannot exist here (the Quanser SDK), said to be stand-ins."""


def _forget_quanser() -> None:
    for name in [n for n in sys.modules if n == "quanser" or n.startswith("quanser.")]:
        del sys.modules[name]


@pytest.fixture
def hw(monkeypatch):
    """The stand-in ``quanser.hardware``, importable for the test's duration, knobs reset."""
    monkeypatch.syspath_prepend(str(STANDINS))
    _forget_quanser()
    from quanser import hardware

    hardware.reset()
    yield hardware
    hardware.reset()
    _forget_quanser()


_EXIT_STATUS = {}


def pytest_sessionfinish(session, exitstatus):
    _EXIT_STATUS["status"] = int(exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    """Leave without the interpreter's teardown once pytest has reported, as
    ``cosim.cli.console_main`` does: the pythonfmu libraries loaded by the tests tear their
    interpreter state down at exit, racing CPython's finalisation, and the process aborted
    now and then after the summary ("corrupted double-linked list"), failing a green run."""
    if "status" in _EXIT_STATUS:
        import atexit

        atexit._run_exitfuncs()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_EXIT_STATUS["status"])
