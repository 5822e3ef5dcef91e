"""Finding a component's FMU: a project FMU by name (built on demand) or a file path."""
from __future__ import annotations

from pathlib import Path

from cosim.exceptions import ConfigError, FMUError

from .build import FMUS, build_fmu, is_current


def resolve_fmu(reference: str, fmu_dir: Path) -> Path:
    """Path of a component's FMU: a project FMU name (built on demand, and built again when
    the one in ``fmu_dir`` is not from the current sources) or a file path."""
    if reference in FMUS:
        path = fmu_dir / f"{reference}.fmu"
        if not path.is_file() or not is_current(path, reference):
            build_fmu(reference, fmu_dir)
        return path
    path = Path(reference)
    if path.suffix != ".fmu":
        raise ConfigError(f"FMU {reference!r}: not a project FMU ({', '.join(FMUS)}) nor a .fmu path")
    return path


def model_identifier(reference: str, fmu_dir: Path | str) -> str:
    """The model identifier of a component's FMU (a project name is its own)."""
    if reference in FMUS:
        return reference
    from fmpy import read_model_description

    try:
        md = read_model_description(str(resolve_fmu(reference, Path(fmu_dir))), validate=False)
    except Exception as exc:  # noqa: BLE001 - FMPy raises bare exceptions for bad archives
        raise FMUError(f"{reference}: not a readable FMU ({type(exc).__name__}: {exc})") from None
    return md.coSimulation.modelIdentifier if md.coSimulation else md.modelName
