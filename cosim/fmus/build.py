"""Build the project's FMUs with pythonfmu, bundling the model library under unique names.

pythonfmu FMUs share one interpreter and one module cache: a second FMU whose bundled
module has the same name as the first's silently runs the first one's code. Every FMU
therefore gets its own copy of ``fmu_src`` and ``fmu_slave``, renamed with the FMU's prefix
(``aero2plant_fmu_src``, ...), and the absolute imports of those packages in the copy are
rewritten to the new names (the way vendoring tools rename packages).

The module pythonfmu names as the FMU's slave module is a two-line stand-in that imports the
slave class from the real one (``<module>_impl``): pythonfmu 0.7 runs the slave module's
source again at every fmi2Instantiate (its ``findClass``) and keeps a reference to every
class that run defines, so a real slave module left a new class, with its variable table,
behind at each instantiation (about 25 KB, benchmarks/instance_leak.py); the stand-in's run
defines none. See :data:`SLAVE_MODULE`.

pythonfmu's FMU is then finished by :func:`cosim.fmus.native.finish_fmu`: the native loader
as its linux64 library, so that hosts with no Python in them load it, and what it needs on
the target declared in its model description.
"""
from __future__ import annotations

import fnmatch
import functools
import hashlib
import os
import re
import shutil
import subprocess
import sys
import tempfile
import zipfile
from dataclasses import dataclass
from importlib.metadata import version
from pathlib import Path

from cosim.exceptions import BuildError

from . import native

LIBRARIES = ("fmu_src", "fmu_slave")
DEFAULT_FMU_DIR = Path("fmus")
"""Where ``python -m cosim build`` writes the FMUs, relative to the working directory."""
FINGERPRINT = "source_fingerprint.txt"
"""In an FMU's resources: the :func:`source_fingerprint` it was built from."""

_IMPORT = re.compile(r"^(\s*)(from|import)\s+(" + "|".join(LIBRARIES) + r")\b", re.MULTILINE)
IMPLEMENTATION = "_impl"
"""Suffix of the bundled module that holds the slave class (:data:`SLAVE_MODULE`)."""
SLAVE_MODULE = '''"""The slave module pythonfmu runs: the {name} class of {implementation}.

pythonfmu 0.7's findClass runs this source again at every fmi2Instantiate, with this
module's namespace as globals and a new dict as locals, keeps a reference to every class
that run binds (the class's __mro__ as a list, never released) and releases a reference to
this namespace it does not own. Here that run binds the one class already imported, and
gives the namespace the reference findClass takes from it.
"""
import ctypes as _ctypes
import sys as _sys

from {implementation} import {name}

if locals() is not globals():  # findClass's run, not the import
    _ctypes.pythonapi.Py_IncRef(_ctypes.py_object(globals()))
    # findClass has put the resources folder first on sys.path once more: one entry is
    # enough (the others are the earlier instantiations').
    _sys.path[1:] = [entry for entry in _sys.path[1:] if entry != _sys.path[0]]
'''
_NOT_BUNDLED = ("__pycache__", "*.pyc")
"""What staging leaves out of the libraries (and the fingerprint, which hashes what is in)."""


@dataclass(frozen=True)
class FMUSpec:
    """One FMU of the project.

    Attributes
    ----------
    name : str
        Model identifier and file name (``Aero2Plant`` gives ``Aero2Plant.fmu``).
    package : str
        Package that holds the slave module.
    module : str
        Slave module (unique across the project's FMUs).
    options : dict
        pythonfmu model options (``canGetAndSetFMUstate`` ...).
    packages : tuple of str
        What the slave imports beyond the standard library and its bundled copies, which
        the target's CPython must have (declared in the model description).
    """

    name: str
    package: str
    module: str
    options: tuple[tuple[str, bool], ...]
    packages: tuple[str, ...] = ()

    @property
    def prefix(self) -> str:
        """Prefix of the bundled library copies."""
        return self.name.lower()


_STATEFUL = (("needsExecutionTool", False), ("canHandleVariableCommunicationStepSize", True),
             ("canGetAndSetFMUstate", True), ("canSerializeFMUstate", True))
_HARDWARE = (("needsExecutionTool", False), ("canHandleVariableCommunicationStepSize", False),
             ("canGetAndSetFMUstate", False), ("canSerializeFMUstate", False),
             ("canBeInstantiatedOnlyOncePerProcess", True))
"""What is true of a device in the loop: no rollback, one fixed step, one instance."""
FMUS = {
    "Aero2Plant": FMUSpec("Aero2Plant", "plant_fmu", "aero2plant_slave", _STATEFUL),
    "IPBSMC": FMUSpec("IPBSMC", "controller_fmu", "ipbsmc_slave", _STATEFUL),
    "PID": FMUSpec("PID", "controller_fmu", "pid_slave", _STATEFUL),
    "LQR": FMUSpec("LQR", "controller_fmu", "lqr_slave", _STATEFUL, ("numpy", "scipy")),
    "SMC": FMUSpec("SMC", "controller_fmu", "smc_slave", _STATEFUL),
    "Aero2Estimator": FMUSpec("Aero2Estimator", "controller_fmu", "aero2estimator_slave", _STATEFUL),
    "Aero2HIL": FMUSpec("Aero2HIL", "plant_fmu", "aero2hil_slave", _HARDWARE),
}


def _package_dir(package: str) -> Path:
    module = __import__(package)
    return Path(module.__file__).parent


def _rename_imports(source: str, prefix: str) -> str:
    return _IMPORT.sub(lambda m: f"{m.group(1)}{m.group(2)} {prefix}_{m.group(3)}", source)


def _stage(spec: FMUSpec, stage: Path) -> tuple[Path, list[Path]]:
    """Copy the slave module (as :data:`SLAVE_MODULE` and its implementation) and the
    renamed libraries into ``stage``; return the script and what else the FMU bundles."""
    script = stage / f"{spec.module}.py"
    implementation = stage / f"{spec.module}{IMPLEMENTATION}.py"
    source = (_package_dir(spec.package) / f"{spec.module}.py").read_text(encoding="utf-8")
    implementation.write_text(_rename_imports(source, spec.prefix), encoding="utf-8")
    script.write_text(SLAVE_MODULE.format(name=spec.name, implementation=implementation.stem),
                      encoding="utf-8")
    libraries = [implementation]
    for library in LIBRARIES:
        target = stage / f"{spec.prefix}_{library}"
        shutil.copytree(_package_dir(library), target,
                        ignore=shutil.ignore_patterns(*_NOT_BUNDLED))
        for path in target.rglob("*.py"):
            path.write_text(_rename_imports(path.read_text(encoding="utf-8"), spec.prefix),
                            encoding="utf-8")
        libraries.append(target)
    for path in [script, implementation,
                 *(p for lib in libraries[1:] for p in lib.rglob("*.py"))]:
        leftover = _IMPORT.search(path.read_text(encoding="utf-8"))
        if leftover:
            raise BuildError(f"{path.name}: import of {leftover.group(3)} was not renamed")
    return script, libraries


@functools.cache
def source_fingerprint(name: str) -> str:
    """A hash of what FMU ``name`` is built from: its slave module, the files of the
    libraries it bundles, this module (which stages them), the native loader and the module
    that installs it, its options and pythonfmu's version (the sources do not change while a
    process runs)."""
    spec = FMUS[name]
    digest = hashlib.sha256(f"{spec}|pythonfmu {version('pythonfmu')}".encode())
    files = [(f"{spec.module}.py", _package_dir(spec.package) / f"{spec.module}.py"),
             ("cosim/fmus/build.py", Path(__file__)),
             ("cosim/fmus/native.py", Path(native.__file__)),
             ("cosim/fmus/loader.c", native.SOURCE)]
    for library in LIBRARIES:
        root = _package_dir(library)
        files += sorted((f"{library}/{p.relative_to(root).as_posix()}", p) for p in root.rglob("*")
                        if p.is_file() and not _left_out(p.relative_to(root)))
    for label, path in files:
        digest.update(label.encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


def _left_out(relative: Path) -> bool:
    return any(fnmatch.fnmatch(part, pattern) for part in relative.parts for pattern in _NOT_BUNDLED)


def is_current(path: Path, name: str) -> bool:
    """Whether the FMU at ``path`` was built from the sources of FMU ``name`` as they are
    now (an FMU of an older checkout, or of no checkout, is not), and with the native
    loader if it can be compiled now (one built where there was no compiler is not, once
    there is one)."""
    try:
        with zipfile.ZipFile(path) as archive:
            built_from = archive.read(f"resources/{FINGERPRINT}").decode("ascii").strip()
            has_loader = f"binaries/linux64/{name}_pythonfmu.so" in archive.namelist()
    except (OSError, KeyError, UnicodeDecodeError, zipfile.BadZipFile):
        return False
    if built_from != source_fingerprint(name):
        return False
    return has_loader or native.loader_library() is None  # compiled once per process


def _forget_modules(prefixes: tuple[str, ...]) -> None:
    # The builder imports the staged modules; drop them so that an FMU loaded later in this
    # process imports its own bundled copy, not the deleted staging one.
    for name in list(sys.modules):
        if name.startswith(prefixes):
            del sys.modules[name]


def _pythonfmu_is_installed_copy() -> bool:
    # A loaded pythonfmu FMU puts its resources folder first on sys.path and imports the copy
    # of pythonfmu bundled there, which has no binaries: a builder imported after that writes
    # FMUs without binaries/. Such a process builds in a fresh interpreter instead.
    module = sys.modules.get("pythonfmu")
    if module is None:
        return True
    return (Path(module.__file__).parent / "resources" / "binaries").is_dir()


def _build_in_subprocess(name: str, out_dir: Path) -> Path:
    proc = subprocess.run([sys.executable, "-m", "cosim", "build", name, "--out", str(out_dir)],
                          capture_output=True, text=True, cwd=Path(__file__).parents[2])
    target = out_dir / f"{name}.fmu"
    if proc.returncode != 0 or not target.is_file():
        last = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        raise BuildError(f"building {name}.fmu failed: {last}")
    for line in proc.stderr.splitlines():  # the child's warning (built without the loader)
        if line.startswith("WARNING:"):
            print(line, file=sys.stderr)
    return target


def build_fmu(name: str, out_dir: Path | str = DEFAULT_FMU_DIR) -> Path:
    """Build one FMU of :data:`FMUS` into ``out_dir``; return its path.

    Raises
    ------
    BuildError
        If ``name`` is unknown or pythonfmu fails.
    """
    if name not in FMUS:
        raise BuildError(f"unknown FMU {name!r}: choose from {', '.join(FMUS)}")
    spec = FMUS[name]
    out_dir = Path(out_dir).resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    if not _pythonfmu_is_installed_copy():
        return _build_in_subprocess(name, out_dir)
    from pythonfmu.builder import FmuBuilder

    target = out_dir / f"{spec.name}.fmu"
    # Written under a private name, then renamed: two runs that both find the FMU stale
    # must not write one zip at once (pythonfmu writes its destination in place).
    private = out_dir / f".{spec.name}-{os.getpid()}.fmu"
    saved_path = list(sys.path)
    with tempfile.TemporaryDirectory(prefix=f"{spec.prefix}_stage_") as tmp:
        script, libraries = _stage(spec, Path(tmp))
        fingerprint = Path(tmp) / FINGERPRINT
        fingerprint.write_text(source_fingerprint(name) + "\n", encoding="ascii")
        try:
            built = FmuBuilder.build_FMU(script, dest=private, project_files=[*libraries, fingerprint],
                                         **dict(spec.options))
        except Exception as exc:  # pythonfmu raises bare exceptions of many kinds
            raise BuildError(f"building {spec.name}.fmu failed: {type(exc).__name__}: {exc}") from exc
        finally:
            sys.path[:] = saved_path
            _forget_modules((spec.module, f"{spec.prefix}_"))
    try:
        native.finish_fmu(built, spec.name, spec.packages)
    except (OSError, zipfile.BadZipFile) as exc:
        built.unlink(missing_ok=True)
        raise BuildError(f"building {spec.name}.fmu failed: {exc}") from exc
    os.replace(built, target)
    return target


def build_all(out_dir: Path | str = DEFAULT_FMU_DIR, names: tuple[str, ...] | None = None) -> dict[str, Path]:
    """Build every FMU of the project (or ``names``); return name -> path."""
    return {name: build_fmu(name, out_dir) for name in (names or tuple(FMUS))}
