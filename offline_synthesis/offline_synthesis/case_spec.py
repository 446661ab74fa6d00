"""A grid case as data: which ANDES case, which loads carry EVs, the fleet, the attacked buses.

A case file (YAML, e.g. ``case/new_england.yaml``) is the one place a grid's bus lists live;
the contract, the nodes' defaults, the synthesis and the studies take their channels from it.
:func:`load_case_spec` validates a file without loading ANDES (one :class:`CaseError` line
naming the key); :meth:`CaseSpec.check_against` compares it with the loaded ANDES system.

Units: MW.
"""

from __future__ import annotations

import dataclasses
from importlib import resources
from pathlib import Path

from .errors import CaseError

#: The packaged case files, by name.
PACKAGED = {"new_england": "new_england.yaml"}
FLEET_SPLITS = ("by_load", "equal")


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

    @property
    def load_buses(self) -> tuple:
        return tuple(self.loads_mw)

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
        load = np.array([self.loads_mw[b] for b in buses], dtype=float)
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
    known = {"name", "description", "andes_case", "pss", "loads_mw", "ev_buses", "fleet",
             "attack_buses", "attack4_buses"}
    extra = sorted(set(data) - known)
    if extra:
        raise CaseError(f"{where}: unknown key {extra[0]!r} (known: {', '.join(sorted(known))})")
    for key in ("name", "andes_case", "loads_mw", "attack_buses"):
        if key not in data:
            raise CaseError(f"{where}: {key} is missing")
    andes_case = Path(str(data["andes_case"]))
    if not andes_case.is_absolute():
        andes_case = source.parent / andes_case
    loads = data["loads_mw"]
    if not isinstance(loads, dict) or not loads:
        raise CaseError(f"{where}: loads_mw: expected a mapping bus: MW")
    loads_mw = {}
    for b, mw in loads.items():
        if isinstance(b, bool) or not isinstance(b, int):
            raise CaseError(f"{where}: loads_mw: bus {b!r} is not a bus number")
        if isinstance(mw, bool) or not isinstance(mw, (int, float)) or mw < 0:
            raise CaseError(f"{where}: loads_mw: bus {b}: expected a load >= 0 MW, got {mw!r}")
        loads_mw[b] = float(mw)
    ev = data.get("ev_buses", "all")
    ev_buses = tuple(loads_mw) if ev == "all" else _buses(f"{where}: ev_buses", ev)
    attack = _buses(f"{where}: attack_buses", data["attack_buses"])
    attack4 = _buses(f"{where}: attack4_buses", data["attack4_buses"]) \
        if "attack4_buses" in data else attack
    for key, listed in (("ev_buses", ev_buses), ("attack_buses", attack), ("attack4_buses", attack4)):
        bad = [b for b in listed if b not in loads_mw]
        if bad:
            raise CaseError(f"{where}: {key}: bus {bad[0]} is not a load bus of the case "
                            "(loads_mw)")
    fleet = data.get("fleet", {}) or {}
    if not isinstance(fleet, dict) or set(fleet) - {"total_mw", "split"}:
        raise CaseError(f"{where}: fleet: expected total_mw and split")
    total = fleet.get("total_mw", 0.0)
    if isinstance(total, bool) or not isinstance(total, (int, float)) or total < 0:
        raise CaseError(f"{where}: fleet.total_mw: expected MW >= 0, got {total!r}")
    split = fleet.get("split", "by_load")
    if split not in FLEET_SPLITS:
        raise CaseError(f"{where}: fleet.split: expected one of {', '.join(FLEET_SPLITS)}, got {split!r}")
    pss = data.get("pss", True)
    if not isinstance(pss, bool):
        raise CaseError(f"{where}: pss: expected true or false, got {pss!r}")
    return CaseSpec(name=str(data["name"]), andes_case=andes_case, pss=pss, loads_mw=loads_mw,
                    ev_buses=ev_buses, fleet_mw=float(total), fleet_split=split,
                    attack_buses=attack, source=source, attack4_buses=attack4)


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


#: The project's default grid.
NEW_ENGLAND = load_case_spec("new_england")

__all__ = ["CaseSpec", "NEW_ENGLAND", "load_case_spec", "parse_case_spec", "PACKAGED"]
