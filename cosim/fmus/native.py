"""The FMUs' native loader: what lets a host with no Python in it (a native FMI tool) load
them, and what each FMU declares it needs on the target.

pythonfmu's library does not link libpython and loads only into a process that has a
CPython. :func:`finish_fmu` puts the project's loader (``loader.c``, compiled at build time
by :mod:`cosim.fmus.compiler`) in its place as ``binaries/linux64/<id>.so``, moves
pythonfmu's library beside it as ``<id>_pythonfmu.so`` (pythonfmu finds the FMU's
resources from fmi2Instantiate's ``fmuResourceLocation``, not from its own path), records
the interpreter that built the FMU in ``resources/python_runtime.txt`` and the FMU's GUID in
``resources/guid.txt`` (checked at fmi2Instantiate). In a Python host the
loader only forwards the calls; elsewhere it loads that interpreter's libpython, or the one
named by :data:`LIBPYTHON_VARIABLE` (see ``loader.c``). Without a compiler the FMU keeps
pythonfmu's library as ``<id>.so`` (Python hosts only), and the build says so once.

Every FMU's model description says what it needs on the target: its ``description`` ends
with a sentence saying so, and a ``VendorAnnotations`` entry (tool :data:`TOOL`) carries
the same for programs.
"""
from __future__ import annotations

import os
import platform
import sys
import sysconfig
import zipfile
from pathlib import Path
from xml.etree import ElementTree
from xml.etree.ElementTree import Element, SubElement

from .compiler import cached_library

SOURCE = Path(__file__).with_name("loader.c")
LIBPYTHON_VARIABLE = "AERO2_FMU_LIBPYTHON"
"""Environment variable: the path of a libpython3.X.so that the loader takes instead of the
interpreter that built the FMU (read at fmi2Instantiate in hosts with no Python)."""
REQUIRED_PYTHON = (3, 11)
"""The oldest CPython the FMUs run on: the bundled code reads TOML with ``tomllib``."""
RUNTIME_RECORD = "python_runtime.txt"
"""In an FMU's resources: the interpreter that built it (read by ``loader.c``)."""
GUID_RECORD = "guid.txt"
"""In an FMU's resources: its model description's ``guid``, which ``loader.c`` checks
fmi2Instantiate's ``fmuGUID`` against (the resources folder is the one part of the FMU whose
path a host gives)."""
TOOL = "ipbsmc-aero2"
"""The ``Tool`` name of the model description's vendor annotation."""
FLAGS = ("-O2", "-shared", "-fPIC", "-fvisibility=hidden", "-pthread",
         f"-DREQUIRED_MINOR={REQUIRED_PYTHON[1]}")
"""Only the FMI functions are exported (hidden visibility for the rest)."""
LIBRARIES = ("-ldl",)
"""dlopen's library on glibc before 2.34 (part of libc since)."""

_loader: Path | None = None
_unavailable: str | None = None


def loader_library() -> Path | None:
    """The compiled loader (compiled on first use, cached), or None after one warning line
    on stderr saying why and what the FMUs built without it can do."""
    global _loader, _unavailable
    if _loader is None and _unavailable is None:
        try:
            if platform.machine() != "x86_64":  # what binaries/linux64 holds
                raise OSError(f"binaries/linux64 is x86-64 and this machine is "
                              f"{platform.machine()}")
            _loader = cached_library(SOURCE, FLAGS, LIBRARIES)
        except (OSError, RuntimeError) as exc:
            _unavailable = str(exc)
            print(f"WARNING: the FMUs are built without their native loader ({exc}): they load "
                  f"in Python hosts (FMPy, libcosimpy) but not in native FMI tools", file=sys.stderr)
    return _loader


def libpython() -> str | None:
    """This interpreter's shared libpython (the name the dynamic linker knows it by), or
    None for a CPython built without one."""
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    for name in (sysconfig.get_config_var("INSTSONAME"), sysconfig.get_config_var("LDLIBRARY")):
        if name and ".so" in name and (Path(libdir) / name).is_file():
            return str(Path(libdir) / name)
    return None


def runtime_record() -> str:
    """The text of :data:`RUNTIME_RECORD` for this interpreter: its libpython (empty for a
    static build), its executable (argv[0] of the embedded interpreter, which so finds its
    standard library and a venv's site-packages) and its version (for messages)."""
    return (f"# The CPython that built this FMU. In a host with no Python, binaries/linux64 loads\n"
            f"# it, unless ${LIBPYTHON_VARIABLE} names another libpython3.X.so.\n"
            f"libpython={libpython() or ''}\n"
            f"executable={sys.executable}\n"
            f"version={platform.python_version()}\n")


def requirement_sentence(identifier: str, packages: tuple[str, ...], native: bool) -> str:
    """The sentence that ends the FMU's ``description``."""
    needs = f"CPython >= {REQUIRED_PYTHON[0]}.{REQUIRED_PYTHON[1]}"
    if packages:
        needs += f" with {' and '.join(packages)}"
    if native:
        return (f"Needs {needs} on the target: in a host with no Python, "
                f"binaries/linux64/{identifier}.so loads the CPython that built the FMU, or the "
                f"libpython3.X.so named by the environment variable {LIBPYTHON_VARIABLE}.")
    return (f"Needs {needs} in the host process: built without its native loader, it loads "
            f"in Python hosts (FMPy, libcosimpy) only.")


def declare_requirements(xml: bytes, identifier: str, packages: tuple[str, ...],
                         native: bool) -> bytes:
    """pythonfmu's model description with the requirements declared."""
    root = ElementTree.fromstring(xml)
    sentence = requirement_sentence(identifier, packages, native)
    description = root.get("description", "").rstrip()
    if description and not description.endswith("."):
        description += "."
    root.set("description", f"{description} {sentence}".lstrip())
    annotations = root.find("VendorAnnotations")  # the slave's own, if it wrote one
    written = annotations is not None
    if not written:
        annotations = Element("VendorAnnotations")
    # One element: the schema's Tool holds at most one.
    needs = SubElement(SubElement(annotations, "Tool", name=TOOL), "Requirements",
                       python=f">={REQUIRED_PYTHON[0]}.{REQUIRED_PYTHON[1]}")
    if packages:
        needs.set("packages", " ".join(packages))
    if native:
        needs.set("nativeLoader", f"binaries/linux64/{identifier}.so")
        needs.set("pythonfmuLibrary", f"binaries/linux64/{identifier}_pythonfmu.so")
        needs.set("libpythonVariable", LIBPYTHON_VARIABLE)
        needs.set("runtimeRecord", f"resources/{RUNTIME_RECORD}")
    ElementTree.indent(annotations, space="\t", level=1)
    annotations.tail = "\n\t"
    if not written:
        # FMI 2.0's order: ... LogCategories, DefaultExperiment, VendorAnnotations, ModelVariables
        root.insert(list(root).index(root.find("ModelVariables")), annotations)
    return ElementTree.tostring(root, encoding="UTF-8", xml_declaration=True)


def _entry(info: zipfile.ZipInfo, name: str, mode: int | None = None) -> zipfile.ZipInfo:
    """An entry ``name`` like ``info`` (its date, compression and file mode, or ``mode``)."""
    entry = zipfile.ZipInfo(name, date_time=info.date_time)
    entry.compress_type = info.compress_type
    entry.external_attr = info.external_attr if mode is None else mode << 16
    return entry


def finish_fmu(fmu: Path, identifier: str, packages: tuple[str, ...] = ()) -> None:
    """Rewrite the FMU pythonfmu wrote at ``fmu``: the native loader in place of pythonfmu's
    linux64 library (when it can be compiled), the runtime and GUID records, and the
    requirements in the model description (``packages``: what it imports beyond the standard
    library)."""
    loader = loader_library()
    library = f"binaries/linux64/{identifier}.so"
    rewritten = fmu.with_name(f"{fmu.name}.rewrite")
    try:
        with zipfile.ZipFile(fmu) as source, zipfile.ZipFile(rewritten, "w") as target:
            for info in source.infolist():
                data = source.read(info)
                if info.filename == "modelDescription.xml":
                    guid = ElementTree.fromstring(data).get("guid", "")
                    data = declare_requirements(data, identifier, packages, loader is not None)
                elif info.filename == library and loader is not None:
                    target.writestr(_entry(info, f"binaries/linux64/{identifier}_pythonfmu.so"), data)
                    data = loader.read_bytes()
                target.writestr(info, data)
            if loader is not None:
                info = source.getinfo("modelDescription.xml")
                for name, text in ((RUNTIME_RECORD, runtime_record()), (GUID_RECORD, f"{guid}\n")):
                    target.writestr(_entry(info, f"resources/{name}", 0o644), text)
        os.replace(rewritten, fmu)
    finally:
        rewritten.unlink(missing_ok=True)
