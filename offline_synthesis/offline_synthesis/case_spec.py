"""A grid case as data: which ANDES case, which loads carry EVs, the fleet, the attacked buses.

A case file (YAML, e.g. ``case/new_england.yaml``) is the one place a grid's bus lists live;
the contract, the nodes' defaults, the synthesis and the studies take their channels from it.
:func:`load_case_spec` validates a file without loading ANDES (one :class:`CaseError` line
naming the key); :meth:`CaseSpec.load_andes` loads its ANDES case (an xlsx, or a PSS/E raw
file with its dyr, with the case file's parameter ``changes`` applied) and
:meth:`CaseSpec.check_against` compares the two.  :func:`resolve_case` turns what a user
types after ``--case`` (a packaged name, a case file or a bare ANDES file) into a spec.

Units: MW.
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
from importlib import resources
from pathlib import Path

from .cache import cache_root, write_atomic
from .errors import CaseError

#: The packaged case files, by name.
PACKAGED = {"new_england": "new_england.yaml", "npcc": "npcc.yaml", "wecc": "wecc.yaml"}
FLEET_SPLITS = ("by_load", "equal")
#: Prefix of a path inside ANDES's own case library (``andes:npcc/npcc.raw``).
ANDES_PREFIX = "andes:"


@dataclasses.dataclass(frozen=True)
class Change:
    """One parameter change applied to the loaded ANDES case (a documented case fix).

    ``idx`` is a device idx of ``model`` or ``'all'``; ``value`` is in ANDES's units of the
    parameter (per unit on the device base unless ANDES says otherwise).
    """

    model: str
    idx: str
    param: str
    value: float


@dataclasses.dataclass(frozen=True)
class CaseSpec:
    """A validated case file.

    Attributes
    ----------
    name : str
    andes_case : Path            the ANDES case file
    pss : bool                   stabilizers in service by default
    loads_mw : dict[int, float]  active load per load bus, MW (the ANDES case's PQ loads)
    ev_buses : tuple of int      buses with an aggregate EV load, in channel order
    fleet_mw : float             EV fleet, MW
    fleet_split : str            'by_load' or 'equal'
    attack_buses : tuple of int  buses of the paper-like attacks (1-3)
    source : Path                the file it came from
    attack4_buses : tuple of int buses of the paper's attack 4 (default: ``attack_buses``)
    dyr : Path or None           PSS/E dynamic data of a raw ``andes_case``
    changes : tuple of Change    parameter changes applied after loading (case fixes)
    linear_model : Path or None  the full-order LinearModel (.npz) of the case with its EV and
                                 attack buses (``evshield model --case NAME --save PATH``)
    attack_mw : float            total load of the paper-like attacks 1-3, MW (default: 13 % of
                                 the net load, as the paper's 800 MW on New England)
    checked : bool               ``loads_mw`` describes ``andes_case`` (False for a bare ANDES
                                 file given in place of the spec's, see :func:`resolve_case`)
    r_rel : float                effort weight of the robust designs (``evshield synthesize``
                                 without ``--r-rel``): the one whose gain verifies on this grid
                                 (default 0.1)
    """

    name: str
    andes_case: Path
    pss: bool
    loads_mw: dict
    ev_buses: tuple
    fleet_mw: float
    fleet_split: str
    attack_buses: tuple
    source: Path
    attack4_buses: tuple = ()
    dyr: Path | None = None
    changes: tuple = ()
    attack_mw: float = 0.0
    linear_model: Path | None = None
    checked: bool = True
    r_rel: float = 0.1

    @property
    def attack4_mw(self) -> float:
        """Attack 4's total, MW: 19 % of its buses' load (the paper's 395.96 MW on New England)."""
        return round(0.19 * sum(self.loads_mw[b] for b in self.attack4_buses), 2)

    @property
    def load_buses(self) -> tuple:
        return tuple(self.loads_mw)

    def digest(self, pss: bool | None = None, ev_buses=None) -> str:
        """:func:`case_digest` of this case (default: its PSS flag and EV buses)."""
        return case_digest(self.andes_case, pss=self.pss if pss is None else pss,
                           ev_buses=self.ev_buses if ev_buses is None else ev_buses,
                           dyr=self.dyr, changes=self.changes)

    def load_andes(self):
        """The ANDES system of this case, loaded with ``setup=False``, changes applied.

        An xlsx case is read from its JSON twin in the cache (:func:`json_twin`; written on
        the first load, and again if it cannot be read).

        Raises
        ------
        CaseError
            The case or dyr file is missing or names a model ANDES does not support, or a
            change names an unknown model, device or parameter.
        """
        import contextlib
        import io

        import andes

        for what, path in (("andes_case", self.andes_case), ("dyr", self.dyr)):
            if path is not None and not path.is_file():
                raise CaseError(f"{self.source}: {what}: {path} does not exist")
        twin = json_twin(self.andes_case) if self.dyr is None and \
            self.andes_case.suffix.lower() == ".xlsx" else None
        unsupported = _Unsupported()
        logger = logging.getLogger("andes")
        logger.addHandler(unsupported)
        try:
            with contextlib.redirect_stdout(io.StringIO()):
                ss = None
                if twin is not None and twin.is_file():
                    try:
                        ss = andes.load(str(twin), setup=False, no_output=True, default_config=True)
                    except (ValueError, KeyError, TypeError):     # not ANDES JSON: read the xlsx
                        ss = None
                if ss is None:
                    kw = {"addfile": str(self.dyr)} if self.dyr is not None else {}
                    ss = andes.load(str(self.andes_case), setup=False, no_output=True,
                                    default_config=True, **kw)
                    if ss is not None and twin is not None and not unsupported.models:
                        text = io.StringIO()
                        andes.io.json.write(ss, text)
                        write_atomic(twin, text.getvalue().encode())
        finally:
            logger.removeHandler(unsupported)
        if unsupported.models:
            raise CaseError(f"{self.source}: {(self.dyr or self.andes_case).name}: ANDES does not "
                            f"support model {unsupported.models[0]}")
        if ss is None:
            raise CaseError(f"{self.source}: ANDES could not read {self.andes_case.name}")
        for i, c in enumerate(self.changes):
            where = f"{self.source}: changes[{i}]"
            model = ss.models.get(c.model)
            if model is None:
                raise CaseError(f"{where}: ANDES has no model {c.model!r}")
            if c.param not in model.params:
                raise CaseError(f"{where}: {c.model} has no parameter {c.param!r}")
            values = getattr(model, c.param).v
            if c.idx == "all":
                values[:] = [c.value] * len(values)
            elif c.idx in model.idx.v:
                values[list(model.idx.v).index(c.idx)] = c.value
            else:
                raise CaseError(f"{where}: {c.model} has no device {c.idx!r}")
        return ss

    def ev_capacity_mw(self, buses=None, fleet_mw: float | None = None):
        """EV capacity per bus of ``buses`` (default: the EV buses), MW: the fleet spread by load
        (or equally), (len(buses),) ndarray."""
        import numpy as np

        buses = self.ev_buses if buses is None else tuple(buses)
        fleet = self.fleet_mw if fleet_mw is None else float(fleet_mw)
        unknown = [b for b in buses if b not in self.loads_mw]
        if unknown:
            raise CaseError(f"bus {unknown[0]} is not a load bus of the {self.name} case")
        if self.fleet_split == "equal":
            return np.full(len(buses), fleet / len(buses))
        load = np.array([max(self.loads_mw[b], 0.0) for b in buses], dtype=float)
        if not load.sum() > 0:
            raise CaseError(f"buses {list(buses)} carry no load to split the fleet by")
        return fleet * load / load.sum()

    def check_against(self, system) -> None:
        """Compare with a loaded ANDES system (``andes.System``): every listed load is a PQ load
        of the case at its bus with that power, and every EV and attack bus exists.

        Raises
        ------
        CaseError
        """
        buses = {int(b) for b in system.Bus.idx.v}
        for key, listed in (("ev_buses", self.ev_buses), ("attack_buses", self.attack_buses),
                            ("loads_mw", tuple(self.loads_mw))):
            unknown = sorted(set(listed) - buses)
            if unknown:
                raise CaseError(f"{self.source}: {key}: no bus {unknown[0]} in {self.andes_case.name}")
        pq = {}
        for bus, p in zip(system.PQ.bus.v, system.PQ.p0.v):
            pq[int(bus)] = pq.get(int(bus), 0.0) + float(p) * 100.0
        for bus, mw in self.loads_mw.items():
            if bus not in pq:
                raise CaseError(f"{self.source}: loads_mw: bus {bus} has no load in "
                                f"{self.andes_case.name}")
            if abs(pq[bus] - mw) > 1e-6 * max(1.0, abs(mw)):
                raise CaseError(f"{self.source}: loads_mw: bus {bus} is {mw:g} MW here but "
                                f"{pq[bus]:g} MW in {self.andes_case.name}")
        missing = sorted(set(pq) - set(self.loads_mw))
        if missing:
            raise CaseError(f"{self.source}: loads_mw: the load at bus {missing[0]} of "
                            f"{self.andes_case.name} is not listed")


def case_digest(case_path, *, pss: bool, ev_buses, dyr=None, changes=()) -> str:
    """SHA-256 (hex) of what a controller depends on: the ANDES case file's bytes (with its
    dyr and parameter changes, where there are any), the PSS flag and the EV buses.

    Gain files and bags record it.  The attacked buses are not part of it: they change the
    disturbance input, not the plant the gain was designed for.
    """
    h = hashlib.sha256(Path(case_path).read_bytes())
    if dyr is not None or changes:
        h.update(Path(dyr).read_bytes() if dyr is not None else b"")
        h.update(repr([dataclasses.astuple(c) for c in changes]).encode())
    h.update(repr((bool(pss), tuple(map(int, ev_buses)))).encode())
    return h.hexdigest()


#: Folder of the JSON twins of xlsx cases in the project's cache.
TWIN_DIR = "andes-cases"


def json_twin(xlsx_path) -> Path:
    """Where the JSON twin of ANDES xlsx case ``xlsx_path`` is kept (it may not exist yet).

    ANDES reads its JSON format in 0.6 s against 1.4 s for the xlsx (pandas and openpyxl,
    read twice: the data and the ``_config`` sheet), with the same parameters, so
    :meth:`CaseSpec.load_andes` writes the twin on the first load of an xlsx and reads it after
    that.  Its name holds the SHA-256 of the xlsx's bytes and ANDES's version: an edited case or
    another ANDES gives another twin.
    """
    import andes

    path = Path(xlsx_path)
    h = hashlib.sha256(path.read_bytes())
    h.update(f"\0andes {andes.__version__}".encode())
    return cache_root() / TWIN_DIR / f"{path.stem}-{h.hexdigest()[:24]}.json"


def quiet_andes_logging() -> None:
    """ANDES's logger as every routine here wants it: errors to the terminal, no log file.

    ``andes.config_logger`` by default also writes every DEBUG record (two per integration
    step) to a fresh ``<tmp>/andes-XXXXXXXX/andes.log`` that nothing removes, and it makes
    that folder on every call unless given a ``log_path`` (even with ``file=False``); the
    logger's level WARNING keeps those records from being made at all (``_Unsupported``
    reads a warning)."""
    import os

    import andes

    andes.config_logger(stream_level=logging.ERROR, file=False, log_path=os.devnull)
    logging.getLogger("andes").setLevel(logging.WARNING)


class _Unsupported(logging.Handler):
    """Collects the models ANDES's PSS/E reader skips ('Models not yet supported: ...')."""

    def __init__(self):
        super().__init__()
        self.models: list[str] = []

    def emit(self, record):
        msg = record.getMessage()
        if msg.startswith("Models not yet supported:"):
            self.models += [m.strip() for m in msg.split(":", 1)[1].split(",") if m.strip()]


def _andes_path(value, source: Path) -> Path:
    """A case-file path: ``andes:<rel>`` inside ANDES's case library, else relative to ``source``."""
    text = str(value)
    if text.startswith(ANDES_PREFIX):
        import andes

        return Path(andes.get_case(text[len(ANDES_PREFIX):], check=False))
    p = Path(text)
    return p if p.is_absolute() else source.parent / p


_CHANGE_KEYS = {"model", "idx", "param", "value"}


def _changes(where: str, v) -> tuple:
    if v is None:
        return ()
    if not isinstance(v, list):
        raise CaseError(f"{where}: expected a list of {{model, idx, param, value}}")
    out = []
    for i, c in enumerate(v):
        if not isinstance(c, dict) or not _CHANGE_KEYS <= set(c) <= _CHANGE_KEYS | {"why"}:
            raise CaseError(f"{where}[{i}]: expected keys model, idx, param, value (and why), "
                            f"got {c!r}")
        val = c["value"]
        if isinstance(val, bool) or not isinstance(val, (int, float)):
            raise CaseError(f"{where}[{i}].value: expected a number, got {val!r}")
        out.append(Change(str(c["model"]), str(c["idx"]), str(c["param"]), float(val)))
    return tuple(out)


def _buses(where: str, v) -> tuple:
    if not isinstance(v, list) or not v or not all(isinstance(b, int) and not isinstance(b, bool)
                                                   for b in v):
        raise CaseError(f"{where}: expected a non-empty list of bus numbers, got {v!r}")
    if len(set(v)) != len(v):
        raise CaseError(f"{where}: a bus is listed twice: {v}")
    return tuple(v)


def parse_case_spec(data, source: Path) -> CaseSpec:
    """Validate a parsed case mapping (``source``: its file, for messages and relative paths)."""
    where = str(source)
    if not isinstance(data, dict):
        raise CaseError(f"{where}: expected a mapping at the top level")
    known = {"name", "description", "andes_case", "dyr", "changes", "pss", "loads_mw",
             "ev_buses", "fleet", "attack_buses", "attack4_buses", "attack_mw", "linear_model", "r_rel"}
    extra = sorted(set(data) - known)
    if extra:
        raise CaseError(f"{where}: unknown key {extra[0]!r} (known: {', '.join(sorted(known))})")
    for key in ("name", "andes_case", "loads_mw", "attack_buses"):
        if key not in data:
            raise CaseError(f"{where}: {key} is missing")
    andes_case = _andes_path(data["andes_case"], source)
    dyr = _andes_path(data["dyr"], source) if data.get("dyr") else None
    changes = _changes(f"{where}: changes", data.get("changes"))
    loads = data["loads_mw"]
    if not isinstance(loads, dict) or not loads:
        raise CaseError(f"{where}: loads_mw: expected a mapping bus: MW")
    loads_mw = {}
    for b, mw in loads.items():
        if isinstance(b, bool) or not isinstance(b, int):
            raise CaseError(f"{where}: loads_mw: bus {b!r} is not a bus number")
        if isinstance(mw, bool) or not isinstance(mw, (int, float)) or not abs(mw) < 1e6:
            raise CaseError(f"{where}: loads_mw: bus {b}: expected a load in MW, got {mw!r}")
        loads_mw[b] = float(mw)
    ev = data.get("ev_buses", "all")
    # 'all': every bus with a positive load (a negative one is net generation: no EV fleet)
    ev_buses = tuple(b for b, mw in loads_mw.items() if mw > 0) if ev == "all" else \
        _buses(f"{where}: ev_buses", ev)
    attack = _buses(f"{where}: attack_buses", data["attack_buses"])
    attack4 = _buses(f"{where}: attack4_buses", data["attack4_buses"]) \
        if "attack4_buses" in data else attack
    for key, listed in (("ev_buses", ev_buses), ("attack_buses", attack), ("attack4_buses", attack4)):
        bad = [b for b in listed if b not in loads_mw]
        if bad:
            raise CaseError(f"{where}: {key}: bus {bad[0]} is not a load bus of the case "
                            "(loads_mw)")
    low = [b for b in ev_buses if not loads_mw[b] > 0]
    if low:
        raise CaseError(f"{where}: ev_buses: bus {low[0]} has no positive load to carry EVs")
    fleet = data.get("fleet", {}) or {}
    if not isinstance(fleet, dict) or set(fleet) - {"total_mw", "split"}:
        raise CaseError(f"{where}: fleet: expected total_mw and split")
    total = fleet.get("total_mw", 0.0)
    if isinstance(total, bool) or not isinstance(total, (int, float)) or total < 0:
        raise CaseError(f"{where}: fleet.total_mw: expected MW >= 0, got {total!r}")
    split = fleet.get("split", "by_load")
    if split not in FLEET_SPLITS:
        raise CaseError(f"{where}: fleet.split: expected one of {', '.join(FLEET_SPLITS)}, got {split!r}")
    attack_mw = data.get("attack_mw", round(0.13 * sum(loads_mw.values()), -1))
    if isinstance(attack_mw, bool) or not isinstance(attack_mw, (int, float)) or not attack_mw > 0:
        raise CaseError(f"{where}: attack_mw: expected MW > 0, got {attack_mw!r}")
    r_rel = data.get("r_rel", CaseSpec.r_rel)
    if isinstance(r_rel, bool) or not isinstance(r_rel, (int, float)) or not 0 < r_rel < 1e6:
        raise CaseError(f"{where}: r_rel: expected an effort weight > 0, got {r_rel!r}")
    pss = data.get("pss", True)
    if not isinstance(pss, bool):
        raise CaseError(f"{where}: pss: expected true or false, got {pss!r}")
    return CaseSpec(name=str(data["name"]), andes_case=andes_case, pss=pss, loads_mw=loads_mw,
                    ev_buses=ev_buses, fleet_mw=float(total), fleet_split=split,
                    attack_buses=attack, source=source, attack4_buses=attack4, dyr=dyr,
                    changes=changes, attack_mw=float(attack_mw), r_rel=float(r_rel),
                    linear_model=_andes_path(data["linear_model"], source)
                    if data.get("linear_model") else None)


def load_case_spec(path) -> CaseSpec:
    """Read and validate a case file (a path, or the name of a packaged case).

    Raises
    ------
    CaseError
        Missing or unreadable file, bad YAML, or a bad key (one line naming it).
    """
    import yaml

    if str(path) in PACKAGED:
        path = resources.files("offline_synthesis") / "case" / PACKAGED[str(path)]
    path = Path(str(path))
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise CaseError(f"case file {path}: {exc.strerror or exc}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise CaseError(f"case file {path}: not valid YAML: {str(exc).splitlines()[0]}") from None
    return parse_case_spec(data, path)


def resolve_case(case=None) -> CaseSpec:
    """What a user gives as a case -> its spec.

    ``None`` or ``''``: New England; a packaged name (:data:`PACKAGED`) or a case file
    (``.yaml`` / ``.yml``): that spec; a :class:`CaseSpec`: itself; any other existing file: an
    ANDES case of the New England grid (its bus lists and, as every scenario's default
    ``plant.model`` before case files, its linear model), e.g. ``ieee39_op8214.xlsx``.

    Raises
    ------
    CaseError
        No such file or name (one line).
    """
    if isinstance(case, CaseSpec):
        return case
    if case is None or str(case) == "":
        return NEW_ENGLAND
    text = str(case)
    if text in PACKAGED or Path(text).suffix in (".yaml", ".yml"):
        return load_case_spec(text)
    p = Path(text).expanduser()
    if not p.is_file():
        raise CaseError(f"grid case not found: {text} (a case name: {', '.join(PACKAGED)}; "
                        "a case file .yaml; or an ANDES case file of the New England grid)")
    return dataclasses.replace(NEW_ENGLAND, andes_case=p.resolve(), checked=False)


#: The project's default grid.
NEW_ENGLAND = load_case_spec("new_england")

__all__ = ["CaseSpec", "Change", "case_digest", "NEW_ENGLAND", "load_case_spec", "parse_case_spec",
           "resolve_case", "PACKAGED"]
