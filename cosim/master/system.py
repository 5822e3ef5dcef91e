"""A system: slaves and the connections between them, described in a TOML file.

See ``cosim/master/systems/aero2_ipbsmc.toml`` for the format. The pseudo-component ``scenario``
stands for the signals the scenario computes (references, disturbances).
"""
from __future__ import annotations

import ctypes
from dataclasses import dataclass, field
from pathlib import Path

from cosim.exceptions import ConfigError
from cosim.tomlfile import NAME, Fields, read_toml

from .slave import Slave, vr_array

SYSTEM_DIR = Path(__file__).parent / "systems"
DEFAULT_SYSTEM = SYSTEM_DIR / "aero2_ipbsmc.toml"
"""Plant, estimator and controller: the loop as a lab runs it."""
DIRECT_SYSTEM = SYSTEM_DIR / "aero2_ipbsmc_direct.toml"
"""Plant and controller alone, the controller reading the plant's sensors."""
SIGNAL_SOURCE = "scenario"


@dataclass(frozen=True)
class Connection:
    """``source.source_var -> target.target_var``."""

    source: str
    source_var: str
    target: str
    target_var: str

    def __str__(self) -> str:
        return f"{self.source}.{self.source_var} -> {self.target}.{self.target_var}"


@dataclass
class SystemSpec:
    """The content of a system file.

    Attributes
    ----------
    components : dict
        Component name -> FMU reference (a built FMU's name, or a path).
    connections : list of Connection
    order : list of str
        Stepping order for Gauss-Seidel.
    plant, controller : str
        Components that ``--plant`` and ``--controller`` replace.
    estimator : str or None
        The component that gives the controller its angles and rates (a scenario's
        ``[estimator]`` values go to it); None when the controller reads the plant directly.
    source : Path
        The file it was read from (errors name it).
    """

    components: dict[str, str]
    connections: list[Connection]
    order: list[str]
    plant: str
    controller: str
    source: Path
    description: str = ""
    estimator: str | None = None
    replaced_by: dict[str, str] = field(default_factory=dict)
    """Component -> what put another FMU in it (``--plant X``), for errors to name."""

    def replace_fmu(self, role: str, fmu: str, origin: str | None = None) -> None:
        """Point the ``plant`` or ``controller`` component at another FMU; ``origin`` (an
        option, ``--plant X``) is what an error about that component then names."""
        self.components[getattr(self, role)] = fmu
        if origin is not None:
            self.replaced_by[getattr(self, role)] = origin

    def blame(self, *components: str) -> str:
        """What an error about ``components`` names: the system file, or the option that
        put a component's FMU there."""
        origins = [self.replaced_by[c] for c in components if c in self.replaced_by]
        return f"{origins[0]}: the FMU does not fit the system {self.source}" if origins \
            else str(self.source)


def _parse_connection(text: str, source: Path) -> Connection:
    try:
        left, right = (part.strip() for part in text.split("->"))
        src, src_var = left.split(".", 1)
        dst, dst_var = right.split(".", 1)
    except ValueError:
        raise ConfigError(f"{source}: connection {text!r} must read 'A.x -> B.y'") from None
    return Connection(src.strip(), src_var.strip(), dst.strip(), dst_var.strip())


def load_system(path: Path | str = DEFAULT_SYSTEM) -> SystemSpec:
    """Read and check a system file (structure only; variables are checked on connect)."""
    path = Path(path)
    f = Fields(read_toml(path), path)
    description = f.get("description", str, "")
    components_table = f.table("components", required=True)
    components = {}
    for name in components_table.data:
        if not NAME.fullmatch(name):
            raise ConfigError(f"{path}: component name {name!r} must be a plain name (letters, "
                              f"digits, '_', '-', '.', not starting with '.')")
        comp = components_table.table(name)
        fmu = comp.get("fmu", str)
        comp.done()
        candidate = Path(fmu)
        components[name] = str(path.parent / candidate) if candidate.suffix == ".fmu" and not candidate.is_absolute() else fmu
    components_table.done()
    if SIGNAL_SOURCE in components:
        raise ConfigError(f"{path}: component name {SIGNAL_SOURCE!r} is reserved for scenario signals")
    texts = f.get("connections", list)
    order = f.get("order", list, list(components))
    for key, items in (("connections", texts), ("order", order)):
        bad = next((item for item in items if not isinstance(item, str)), None)
        if bad is not None:
            raise ConfigError(f"{path}: field {key!r} must list strings, got {bad!r}")
    connections = [_parse_connection(c, path) for c in texts]
    plant = f.get("plant", str)
    controller = f.get("controller", str)
    estimator = f.get("estimator", str, None)
    f.done()
    for role, name in (("plant", plant), ("controller", controller), ("estimator", estimator)):
        if name is not None and name not in components:
            raise ConfigError(f"{path}: field {role!r} names {name!r}, which is not a component")
    if sorted(order) != sorted(components):
        raise ConfigError(f"{path}: field 'order' must list every component once: {order}")
    for conn in connections:
        for comp in (conn.source, conn.target):
            if comp not in components and comp != SIGNAL_SOURCE:
                raise ConfigError(f"{path}: connection '{conn}' names unknown component {comp!r}")
        if conn.target == SIGNAL_SOURCE:
            raise ConfigError(f"{path}: connection '{conn}' writes into a scenario signal: "
                              f"'{SIGNAL_SOURCE}.x' is a source only (A.x -> B.y reads A.x)")
    for role, name in (("plant", plant), ("controller", controller)):
        twins = [other for other, fmu in components.items() if fmu == components[name]]
        if len(twins) > 1:  # the recorded columns and the metrics are of one plant and one law
            raise ConfigError(f"{path}: components {', '.join(map(repr, twins))} are all the "
                              f"{role}'s FMU {components[name]!r}: a system has one {role}")
    connected = {c for conn in connections for c in (conn.source, conn.target)}
    loose = [name for name in components if name not in connected]
    if loose:
        raise ConfigError(f"{path}: component {loose[0]!r} is connected to nothing: connect it "
                          f"or remove it")
    return SystemSpec(components, connections, order, plant, controller, path, description,
                      estimator)


@dataclass
class Port:
    """A slave with its value-reference and value buffers, built once for the whole run."""

    name: str
    slave: Slave
    input_names: list[str]
    output_names: list[str]
    in_vrs: ctypes.Array = field(repr=False, default=None)
    in_values: ctypes.Array = field(repr=False, default=None)
    out_vrs: ctypes.Array = field(repr=False, default=None)
    out_values: ctypes.Array = field(repr=False, default=None)
    links: list[tuple[int, ctypes.Array, int]] = field(default_factory=list)
    """(input index, source output buffer, source index) per connection into this slave."""
    signal_links: list[tuple[int, int]] = field(default_factory=list)
    """(input index, signal column) per scenario signal into this slave."""

    def load_inputs(self, row) -> None:
        """Fill the input buffer from the sources' output buffers and the signal ``row``."""
        values = self.in_values
        for i, source, j in self.links:
            values[i] = source[j]
        for i, column in self.signal_links:
            values[i] = row[column]


class System:
    """Slaves wired by connections: resolves names, checks causality, type and unit.

    Parameters
    ----------
    spec : SystemSpec
    slaves : dict
        Component name -> instantiated slave.
    signal_names : list of str
        The signals the scenario provides, in column order.
    """

    def __init__(self, spec: SystemSpec, slaves: dict[str, Slave], signal_names: list[str]) -> None:
        self.spec = spec
        self.slaves = slaves
        self.signal_names = list(signal_names)
        self.ports = {name: self._port(name, slave) for name, slave in slaves.items()}
        self._wire()

    def initialize(self, start_time: float, stop_time: float | None, row) -> None:
        """Initialise every slave with its connected inputs at ``start_time``.

        All enter initialisation mode; then, in stepping order, each gets its inputs (from
        the outputs its sources have now, and the scenario's signals of the first step,
        ``row``) and leaves initialisation mode, and its outputs are read again. A slave
        whose initial state depends on its inputs (a controller that starts its integral on
        the sliding surface, an estimator) so starts from the plant's initial state.
        """
        ports = self.ordered_ports()
        for port in ports:
            port.slave.enter_initialization(start_time, stop_time)
        for port in ports:
            port.slave.get_reals(port.out_vrs, port.out_values)
        for port in ports:
            port.load_inputs(row)
            port.slave.set_reals(port.in_vrs, port.in_values)
            port.slave.exit_initialization()
            port.slave.get_reals(port.out_vrs, port.out_values)

    def _var(self, comp: str, name: str, conn: Connection):
        var = self.slaves[comp].variables.get(name)
        if var is None:
            raise ConfigError(f"{self.spec.blame(comp)}: connection '{conn}': {comp} has no "
                              f"variable {name!r}")
        if var.type != "Real":
            raise ConfigError(f"{self.spec.blame(comp)}: connection '{conn}': {comp}.{name} is "
                              f"{var.type}; only Real variables can be connected")
        return var

    def _port(self, name: str, slave: Slave) -> Port:
        inputs = [c.target_var for c in self.spec.connections if c.target == name]
        outputs = [v.name for v in slave.variables.values()
                   if v.causality == "output" and v.type == "Real"]
        for conn in self.spec.connections:
            if conn.source == name:
                var = self._var(name, conn.source_var, conn)
                if var.causality != "output":
                    raise ConfigError(f"{self.spec.blame(name)}: connection '{conn}': "
                                      f"{name}.{conn.source_var} is a {var.causality}, not an output")
        return Port(name, slave, inputs, outputs)

    def _wire(self) -> None:
        seen_targets = set()
        for conn in self.spec.connections:
            target = self._var(conn.target, conn.target_var, conn)
            if target.causality != "input":
                raise ConfigError(f"{self.spec.blame(conn.target)}: connection '{conn}': "
                                  f"{conn.target}.{conn.target_var} is a {target.causality}, not an input")
            if (conn.target, conn.target_var) in seen_targets:
                raise ConfigError(f"{self.spec.source}: connection '{conn}': input already connected")
            seen_targets.add((conn.target, conn.target_var))
            if conn.source == SIGNAL_SOURCE:
                if conn.source_var not in self.signal_names:
                    raise ConfigError(f"{self.spec.source}: connection '{conn}': the scenario has no "
                                      f"signal {conn.source_var!r} (it has {', '.join(self.signal_names)})")
                continue
            source = self._var(conn.source, conn.source_var, conn)
            if source.unit and target.unit and source.unit != target.unit:
                raise ConfigError(f"{self.spec.source}: connection '{conn}': unit mismatch, "
                                  f"{source.unit} -> {target.unit}")
        # Every port's value buffers are consecutive slices of one frame, in stepping order
        # (inputs, then outputs, of each port): an observer copies a whole step at once.
        size = sum(len(p.input_names) + len(p.output_names) for p in self.ports.values())
        self.frame = (ctypes.c_double * max(size, 1))()
        offset = 0
        for port in self.ordered_ports():
            variables = port.slave.variables
            port.in_vrs = vr_array([variables[n].value_reference for n in port.input_names])
            port.out_vrs = vr_array([variables[n].value_reference for n in port.output_names])
            port.in_values, offset = self._slice(offset, len(port.input_names))
            port.out_values, offset = self._slice(offset, len(port.output_names))
        self.frame_size = offset
        for conn in self.spec.connections:
            port = self.ports[conn.target]
            index = port.input_names.index(conn.target_var)
            if conn.source == SIGNAL_SOURCE:
                port.signal_links.append((index, self.signal_names.index(conn.source_var)))
            else:
                src = self.ports[conn.source]
                port.links.append((index, src.out_values, src.output_names.index(conn.source_var)))

    def _slice(self, offset: int, length: int) -> tuple[ctypes.Array, int]:
        array = (ctypes.c_double * length).from_buffer(self.frame, offset * ctypes.sizeof(ctypes.c_double))
        return array, offset + length

    def ordered_ports(self) -> list[Port]:
        """Ports in the system's Gauss-Seidel order."""
        return [self.ports[name] for name in self.spec.order]
