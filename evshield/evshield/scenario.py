"""Scenario files: one YAML describes a whole run; validated, then turned into node parameters.

Schema (every key optional except where marked; defaults shown by
``evshield run --schema``, see :data:`FIELDS`)::

    name: default                # run name (letters, digits, - _ .)
    description: "..."
    duration_s: 30.0             # simulated end time, s
    output_dir: runs             # run folder = <output_dir>/<name>-<UTC time>
    compare_no_mitigation: true  # also run with the defender disabled; report the reduction
    ros:
      domain_id: 42              # ROS_DOMAIN_ID of the run (0..101); discovery is localhost-only
      mode: lockstep             # lockstep (deterministic, as fast as possible) | realtime
      startup_timeout_s: 60      # longest wait for every node to connect (wall s)
      failure_grace_s: 2.0       # after a node died: sim s still recorded, then the run stops
    plant:
      type: linear               # linear (LinearModel .npz) | andes (nonlinear ANDES case)
      model: ""                  # linear: a LinearModel .npz ("" = the case file's linear_model)
      case: ""                   # the grid: a case name (new_england, npcc, wecc), a case file
                                 # (.yaml), or an ANDES file of the New England grid ("" = New England)
      pss: true                  # andes: power-system stabilizers in service
      frame_period_s: 0.01       # PMU frame period, s
    controller:
      gain_file: package://offline_synthesis/gains/mixed_robust
      enabled: true              # false = no mitigation (defender commands zero)
      threshold_hz: 0.03         # the defender engages when any |Δf| exceeds this
      always_engaged: false      # true: engaged from the first frame (paper sections 4.3-4.8)
      case_check: true           # andes: refuse a gain designed for another case (false: on purpose)
    attack:
      type: static               # none | static | switching | dynamic | dynamic_estimator
      start_s: 5.0
      magnitude_mw: 800.0        # total, split over the buses
      buses: null                # null: the case file's attack_buses
      stop_s: null               # end of the attack (null = never)
      freq_hz: 0.0               # switching: frequency (0 = the attacker's reconnaissance finds it)
      model: ""                  # dynamic*: the attacker's LinearModel ("" = plant.model)
    delays:                      # CMS -> EV communication delay (command to effect)
      type: fixed                # fixed | gaussian (truncated to [0, max_ms] by redrawing)
      mean_ms: 0.0               # the fixed delay, or the Gaussian mean
      std_ms: 0.0                # gaussian only
      max_ms: null               # gaussian truncation (null = mean + 3 std)
      per: bus                   # one draw per bus (P and Q together) | per channel
    uncertainty:
      ev_response: 0.0           # applied = (1 + e) command, e uniform in [-this, +this]
      per_frame: true            # redraw e every frame (else once per run)
      seed: 1                    # random seed (delays, uncertainty)
    ev:
      fleet_mw: null             # EV fleet spread over the EV buses (null: the case file's fleet)
      resource_cap_mw: 0.0       # total |P| the defender really has, MW (0 = no cap)
      cluster_evs: 0             # CMS sends whole clusters of this many EVs (0 = continuous)
      rate_kw: 24.0              # charging / V2G rate per EV, kW
      time_of_day_h: null        # capacity from the EV fleet model at this hour (null = fleet_mw)
      include_private: false     # with time_of_day_h: count private (home) EVCSs too
    faults:
      nan_frame_s: null          # a PMU frame at this time carries NaN (test hook)
      seed: 0                    # seed of the random fault choices
      inject: []                 # faults injected into the running graph, e.g.
                                 #   - {kind: loss, topic: pmu, percent: 5}
                                 #   - {kind: kill, node: defender, at_s: 10, restart_after_s: 2}
                                 # kinds and keys: evshield_base.faults (README "Faults")
    metrics:
      window_start_s: null       # start of the mean-|Δf| window (null = attack start)
    nodes:                       # extra ROS parameters per node, passed through verbatim
      grid_sim: {}
      observer: {}
      defender: {}
      cms_ocpp_bridge: {}
      attacker: {}
      recorder: {}

Paths are relative to the scenario file's folder, or ``package://<pkg>/<path>``
inside an installed (or importable) Python package.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import importlib.util
import math
import os
import re
from pathlib import Path
from typing import Any, Callable

import yaml

from .launcher import PLANT_CPU_CHOICES, PRIORITIES, STARTS


class ScenarioError(ValueError):
    """The scenario file is missing, unreadable or invalid (message names file and key)."""


NODE_ROLES = ("grid_sim", "observer", "defender", "cms_ocpp_bridge", "attacker", "recorder")


@dataclasses.dataclass(frozen=True)
class Field:
    """One scenario key: dotted path, default, checker and help text."""

    path: str
    default: Any
    check: Callable[[str, Any], Any]
    help: str


# --------------------------------------------------------------------------- checkers

def _num(lo: float | None = None, hi: float | None = None, *, open_lo: bool = False,
         allow_none: bool = False):
    def check(key: str, v: Any):
        if v is None and allow_none:
            return None
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ScenarioError(f"{key}: expected a number, got {v!r}")
        if lo is not None and (v <= lo if open_lo else v < lo):
            raise ScenarioError(f"{key}: must be {'>' if open_lo else '>='} {lo:g}, got {v!r}")
        if hi is not None and v > hi:
            raise ScenarioError(f"{key}: must be <= {hi:g}, got {v!r}")
        return float(v)
    return check


def _int(lo: int, hi: int):
    def check(key: str, v: Any):
        if isinstance(v, bool) or not isinstance(v, int):
            raise ScenarioError(f"{key}: expected an integer, got {v!r}")
        if not lo <= v <= hi:
            raise ScenarioError(f"{key}: must be in {lo}..{hi}, got {v}")
        return int(v)
    return check


def _plant_cpu(key: str, v: Any):
    if v in PLANT_CPU_CHOICES:
        return v
    if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < 4096:
        names = ", ".join(f"'{c}'" for c in PLANT_CPU_CHOICES)
        raise ScenarioError(f"{key}: expected {names} or a CPU number, got {v!r}")
    return int(v)


def _bool(key: str, v: Any):
    if not isinstance(v, bool):
        raise ScenarioError(f"{key}: expected true or false, got {v!r}")
    return v


def _choice(*options: str):
    def check(key: str, v: Any):
        if v not in options:
            hint = difflib.get_close_matches(str(v), options, n=1)
            raise ScenarioError(f"{key}: expected one of {', '.join(options)}, got {v!r}"
                                + (f" (did you mean {hint[0]!r}?)" if hint else ""))
        return v
    return check


def _str(pattern: str | None = None):
    def check(key: str, v: Any):
        if not isinstance(v, str):
            raise ScenarioError(f"{key}: expected a string, got {v!r}")
        if pattern and not re.fullmatch(pattern, v):
            raise ScenarioError(f"{key}: {v!r} is not allowed (letters, digits, - _ . only)")
        return v
    return check


def _buses(key: str, v: Any):
    """A list of distinct bus numbers or None (the case's); checked against the case later."""
    if v is None:
        return None
    if not isinstance(v, list) or not v or not all(isinstance(b, int) and not isinstance(b, bool)
                                                   for b in v):
        raise ScenarioError(f"{key}: expected a non-empty list of bus numbers, got {v!r}")
    if len(set(v)) != len(v):
        raise ScenarioError(f"{key}: a bus is listed twice: {v}")
    return list(v)


def _mapping(key: str, v: Any):
    if v is None:
        return {}
    if not isinstance(v, dict):
        raise ScenarioError(f"{key}: expected a mapping of parameter: value, got {v!r}")
    for k, x in v.items():
        if not isinstance(k, str):
            raise ScenarioError(f"{key}: parameter names must be strings, got {k!r}")
        if not isinstance(x, (bool, int, float, str, list)):
            raise ScenarioError(f"{key}.{k}: a ROS parameter must be a bool, number, string or "
                                f"list, got {type(x).__name__}")
    return dict(v)


def _faults(key: str, v: Any):
    from evshield_base.faults import FaultSpecError, parse_faults
    try:   # kept as plain mappings (complete, validated), so the scenario dumps to YAML
        return [{"kind": f.kind, **f.keys} for f in parse_faults(v or [], where=key)]
    except FaultSpecError as exc:
        raise ScenarioError(str(exc)) from None


def _path(key: str, v: Any):
    if not isinstance(v, str):
        raise ScenarioError(f"{key}: expected a path, got {v!r}")
    return v


def _station_faults(key: str, v: Any):
    """``ocpp.station_faults``: a list of {station, reject_every, disconnect_after, offline_s,
    credential} mappings (station ids as :func:`cms_ocpp_bridge.link.station_ids` makes them)."""
    if v is None:
        return []
    if not isinstance(v, list):
        raise ScenarioError(f"{key}: expected a list of mappings, got {v!r}")
    keys = {"station": str, "reject_every": int, "disconnect_after": int, "offline_s": (int, float),
            "credential": str}
    out = []
    for i, f in enumerate(v):
        where = f"{key}[{i}]"
        if not isinstance(f, dict) or "station" not in f:
            raise ScenarioError(f"{where}: expected a mapping with a 'station' id, got {f!r}")
        for k, x in f.items():
            if k not in keys:
                raise ScenarioError(f"{where}: unknown key {k!r} (known: {', '.join(keys)})")
            if isinstance(x, bool) or not isinstance(x, keys[k]) or (
                    not isinstance(x, str) and (not math.isfinite(x) or x < 0)):
                raise ScenarioError(f"{where}.{k}: bad value {x!r}")
        if f.get("credential", "wrong_password") not in CREDENTIAL_FAULTS:
            raise ScenarioError(f"{where}.credential: expected one of {', '.join(CREDENTIAL_FAULTS)}, "
                                f"got {f['credential']!r}")
        out.append(dict(f))
    return out


#: ``ocpp.station_faults[].credential``: how a station's credentials are wrong.
CREDENTIAL_FAULTS = ("wrong_password", "foreign_cert", "expired_cert")
DELAY_TYPES = ("fixed", "gaussian")

FIELDS: tuple[Field, ...] = (
    Field("name", "scenario", _str(r"[A-Za-z0-9_.-]+"), "run name"),
    Field("description", "", _str(), "free text"),
    Field("duration_s", 30.0, _num(0.0, 3600.0, open_lo=True), "simulated end time, s"),
    Field("output_dir", "runs", _path, "parent of the run folders (relative to the current dir)"),
    Field("compare_no_mitigation", False, _bool,
          "also run with the defender disabled and report the reduction"),
    Field("ros.domain_id", 42, _int(0, 101), "ROS_DOMAIN_ID of the run"),
    Field("ros.mode", "lockstep", _choice("lockstep", "realtime"),
          "lockstep: the plant waits for every answer (deterministic); realtime: wall clock"),
    Field("ros.priority", "fifo", _choice(*PRIORITIES),
          "CPU scheduling of the control chain's processes (the five nodes, the charging "
          "stations): fifo = SCHED_FIFO 10 where permitted (root or CAP_SYS_NICE; run.json "
          "records what each got), the attacker, off the chain, SCHED_FIFO 5; normal = "
          "unchanged; the recorder always runs normal"),
    Field("ros.cpu_latency_us", 0, _int(-1, 2_000_000_000),
          "limit on the CPUs' wake-up latency held for the run (PM QoS, /dev/cpu_dma_latency), "
          "us: 0 keeps idle cores polling instead of halting, so a node woken by a message runs "
          "at once; -1 = the kernel's own; needs root (run.json records what the kernel applied)"),
    Field("ros.plant_cpu", "last", _plant_cpu,
          "the CPU every thread of the plant (grid_sim) runs on during the run: 'last' = the "
          "highest-numbered CPU the launcher may use (none on a machine with one), 'none' = "
          "any, or a CPU number; the other nodes may use every CPU (run.json: cpu_affinity)"),
    Field("ros.node_start", "fork", _choice(*STARTS),
          "how the run's processes start: fork = forks of one interpreter that has imported "
          "numpy, rclpy and the contract once (evshield.forkserver; started from scratch where "
          "it cannot fork; run.json records how each started), exec = each a new interpreter"),
    Field("ros.startup_timeout_s", 60.0, _num(0.0, 600.0, open_lo=True),
          "longest wait for the graph to connect, wall s"),
    Field("ros.failure_grace_s", 2.0, _num(0.0, 60.0),
          "after a node died: sim s to keep recording before stopping the run"),
    Field("plant.type", "linear", _choice("linear", "andes"), "plant model"),
    Field("plant.model", "", _path,
          "LinearModel .npz of the linear plant and the attacker ('' = the case file's)"),
    Field("plant.case", "", _path, "the grid: a case name (new_england, npcc, wecc), a case file "
          "(.yaml) or an ANDES file of the New England grid ('' = New England)"),
    Field("plant.pss", True, _bool, "ANDES: PSS in service"),
    Field("plant.frame_period_s", 0.01, _num(0.001, 1.0), "PMU frame period, s"),
    Field("plant.input_timing", "average", _choice("average", "exact"),
          "inputs taking effect inside a frame (CMS delays): 'average' = one plant step per frame "
          "with time-averaged inputs (fast), 'exact' = the integration split at each effect time"),
    Field("controller.gain_file", "package://offline_synthesis/gains/mixed_robust", _path,
          "gain file (offline_synthesis.gainfile)"),
    Field("controller.enabled", True, _bool, "false: the defender commands zero (no mitigation)"),
    Field("controller.open_loop", False, _bool,
          "with enabled false: run the grid without its control room (no observer, defender or "
          "CMS bridge; the EV set-points stay zero): the frequencies of the disabled defender's "
          "graph, in less time (the studies' no-mitigation rows)"),
    Field("controller.threshold_hz", 0.03, _num(0.0, 1.0, open_lo=True),
          "the defender engages when any |freq_dev_hz| exceeds this, Hz"),
    Field("controller.always_engaged", False, _bool,
          "engaged from the first frame, no threshold (the paper's sections 4.3-4.8)"),
    Field("controller.case_check", True, _bool,
          "andes: the observer refuses a gain designed for another case (false: on purpose)"),
    Field("attack.type", "static", _choice("none", "static", "switching", "dynamic",
                                           "dynamic_estimator"),
          "attack kind (paper section 4.2)"),
    Field("attack.start_s", 5.0, _num(0.0), "attack start, s"),
    Field("attack.magnitude_mw", 800.0, _num(0.0, 100000.0), "total attack load, MW"),
    Field("attack.buses", None, _buses,
          "attacked buses (split equally; null = the case file's attack_buses)"),
    Field("attack.stop_s", None, _num(0.0, allow_none=True), "attack end, s (null = never)"),
    Field("attack.freq_hz", 0.0, _num(0.0, 50.0),
          "switching: frequency, Hz (0 = found by the attacker's reconnaissance)"),
    Field("attack.model", "", _path,
          "dynamic, dynamic_estimator: the attacker's LinearModel .npz ('' = plant.model)"),
    Field("delays.type", "fixed", _choice(*DELAY_TYPES), "CMS -> EV delay law"),
    Field("delays.mean_ms", 0.0, _num(0.0, 1000.0), "fixed delay, or Gaussian mean, ms"),
    Field("delays.std_ms", 0.0, _num(0.0, 1000.0), "Gaussian standard deviation, ms"),
    Field("delays.max_ms", None, _num(0.0, 1000.0, allow_none=True),
          "Gaussian truncation, ms (null = mean + 3 std)"),
    Field("delays.per", "bus", _choice("bus", "channel"), "one delay draw per bus or per channel"),
    Field("uncertainty.ev_response", 0.0, _num(0.0, 1.0),
          "EV response error half-width (applied = (1 + e) command, |e| <= this)"),
    Field("uncertainty.per_frame", True, _bool, "redraw the EV response error every frame"),
    Field("uncertainty.seed", 1, _int(0, 2**31 - 1), "random seed (delays, uncertainty)"),
    Field("ev.fleet_mw", None, _num(0.0, 1000000.0, open_lo=True, allow_none=True),
          "EV fleet, MW, spread over the EV buses as the case file says (null = its fleet)"),
    Field("ev.resource_cap_mw", 0.0, _num(0.0), "total |P| really available, MW (0 = no cap)"),
    Field("ev.cluster_evs", 0, _int(0, 100000), "CMS sends whole clusters of this many EVs (0 = off)"),
    Field("ev.rate_kw", 24.0, _num(0.0, 1000.0, open_lo=True), "charging / V2G rate per EV, kW"),
    Field("ev.time_of_day_h", None, _num(0.0, 24.0, allow_none=True),
          "EV capacity per bus from the fleet model at this hour (null = ev.fleet_mw by load)"),
    Field("ev.include_private", False, _bool, "with ev.time_of_day_h: private EVCSs count too"),
    Field("ocpp.transport", "none", _choice("none", "websocket"),
          "CMS -> EVs: 'none' (delay and uncertainty modelled in the bridge) or 'websocket' "
          "(an OCPP 2.1 CSMS on 127.0.0.1 and evcs_sim stations; the delay is measured)"),
    Field("ocpp.security_profile", 2, _int(1, 3),
          "websocket: 1 plain ws (loopback only), 2 TLS + Basic auth, 3 mutual TLS"),
    Field("ocpp.stations_per_bus", 1, _int(1, 100), "websocket: charging stations per EV bus"),
    Field("ocpp.processes", 1, _int(1, 16), "websocket: station processes (asyncio tasks in each)"),
    Field("ocpp.pki_dir", "", _path,
          "websocket: a PKI folder of your own (cms_ocpp_bridge.pki layout; '' = a new CA and "
          "certificates in the run folder)"),
    Field("ocpp.answer_timeout_s", 0.25, _num(0.0, 10.0, open_lo=True),
          "websocket: a round waits this long for its stations' reports, wall s"),
    Field("ocpp.validate_every", 0, _int(0, 1000000),
          "websocket: schema-validate the first message of each kind and every n-th after it"),
    Field("ocpp.meter_report_delay_s", 0.005, _num(0.0, 1.0),
          "websocket: a station's meter-value report goes out this long after its set-point's "
          "answer (a newer answer replaces it), wall s"),
    Field("ocpp.station_faults", [], _station_faults,
          "websocket: per-station faults: reject_every, disconnect_after + offline_s, credential"),
    Field("faults.nan_frame_s", None, _num(0.0, allow_none=True), "PMU frame at this time is NaN"),
    Field("faults.seed", 0, _int(0, 2**31 - 1), "seed of the random fault choices"),
    Field("faults.inject", [], _faults, "faults injected into the running graph (list; kinds and "
          "keys in evshield_base.faults)"),
    Field("metrics.window_start_s", None, _num(0.0, allow_none=True),
          "mean-|Δf| window start (null = attack start)"),
    *(Field(f"nodes.{r}", {}, _mapping, f"extra ROS parameters of {r}") for r in NODE_ROLES),
)

_BY_PATH = {f.path: f for f in FIELDS}


def default(key: str) -> Any:
    """The default value of the scenario key ``key`` (dotted)."""
    if key not in _BY_PATH:
        raise ScenarioError(f"unknown scenario key {key!r}")
    return _BY_PATH[key].default

_SECTIONS = {p.rsplit(".", 1)[0] for p in _BY_PATH if "." in p}
for _s in list(_SECTIONS):
    while "." in _s:
        _s = _s.rsplit(".", 1)[0]
        _SECTIONS.add(_s)


@dataclasses.dataclass
class Scenario:
    """A validated scenario.

    Attributes
    ----------
    values : dict      dotted key -> validated value (every key of :data:`FIELDS`)
    source : Path      the file it came from (None for an in-memory dict)
    base_dir : Path    folder that relative paths start from
    """

    values: dict[str, Any]
    source: Path | None
    base_dir: Path

    def __getitem__(self, key: str) -> Any:
        return self.values[key]

    @property
    def name(self) -> str:
        return self.values["name"]

    @property
    def faults(self) -> tuple:
        """``faults.inject`` as :class:`evshield_base.faults.Fault` objects."""
        from evshield_base.faults import parse_faults
        return parse_faults(self.values["faults.inject"])

    def resolve(self, key: str) -> Path:
        """The path of ``key`` (``package://`` or relative to :attr:`base_dir`)."""
        return resolve_path(self.values[key], self.base_dir, key)

    @property
    def case(self):
        """The grid's case file (:class:`offline_synthesis.case_spec.CaseSpec`) of ``plant.case``."""
        return _case_spec(self.values["plant.case"], self.base_dir)

    @property
    def attack_buses(self) -> list[int]:
        """``attack.buses``, or the case file's attack buses."""
        buses = self.values["attack.buses"]
        return list(buses) if buses is not None else list(self.case.attack_buses)

    @property
    def fleet_mw(self) -> float:
        """``ev.fleet_mw``, or the case file's fleet, MW."""
        fleet = self.values["ev.fleet_mw"]
        return float(fleet) if fleet is not None else float(self.case.fleet_mw)

    @property
    def linear_model_path(self) -> Path:
        """``plant.model``, or the case file's linear model."""
        if self.values["plant.model"]:
            return self.resolve("plant.model")
        if self.case.linear_model is None:
            raise ScenarioError(f"{self.source}: plant.model: the {self.case.name} case file names "
                                "no linear_model; give plant.model")
        return self.case.linear_model

    def ev_capacity_mw(self) -> list[float]:
        """EV capacity per EV bus of the case (its order), MW: :attr:`fleet_mw` as the case
        file splits it."""
        return [float(c) for c in self.case.ev_capacity_mw(fleet_mw=self.fleet_mw)]

    def with_values(self, **changes: Any) -> "Scenario":
        """A copy with dotted keys changed (``with_values(**{"controller.enabled": False})``)."""
        values = dict(self.values)
        for key, v in changes.items():
            if key not in _BY_PATH:
                raise ScenarioError(f"unknown scenario key {key!r}")
            values[key] = _BY_PATH[key].check(key, v)
        return Scenario(values, self.source, self.base_dir)

    def to_nested(self) -> dict:
        """The scenario as a nested mapping (what a YAML file would hold)."""
        out: dict = {}
        for key, v in self.values.items():
            d = out
            parts = key.split(".")
            for p in parts[:-1]:
                d = d.setdefault(p, {})
            d[parts[-1]] = v
        return out

    @property
    def window_start_s(self) -> float:
        w = self.values["metrics.window_start_s"]
        if w is not None:
            return w
        return self.values["attack.start_s"] if self.values["attack.type"] != "none" else 0.0


@functools.lru_cache(maxsize=16)
def _case_spec(value: str, base_dir: Path):
    from offline_synthesis.case_spec import PACKAGED, resolve_case
    from offline_synthesis.errors import CaseError

    try:
        if value and value not in PACKAGED:
            return resolve_case(resolve_path(value, base_dir, "plant.case"))
        return resolve_case(value)
    except CaseError as exc:
        raise ScenarioError(f"plant.case: {exc}") from None


def resolve_path(value: str, base_dir: Path, key: str = "path") -> Path:
    """``package://pkg/rel`` -> inside the importable package ``pkg``; else relative to ``base_dir``."""
    if value.startswith("package://"):
        rest = value[len("package://"):]
        pkg, _, rel = rest.partition("/")
        try:
            spec = importlib.util.find_spec(pkg)
        except (ImportError, ValueError):
            spec = None
        if spec is None or not spec.submodule_search_locations:
            raise ScenarioError(f"{key}: Python package {pkg!r} of {value!r} is not importable")
        return Path(list(spec.submodule_search_locations)[0]) / rel
    p = Path(value).expanduser()
    return Path(os.path.normpath(p if p.is_absolute() else base_dir / p))


def _flatten(data: dict, prefix: str, out: dict, source: str) -> None:
    for k, v in data.items():
        if not isinstance(k, str):
            raise ScenarioError(f"{source}: key {k!r} is not a string")
        key = f"{prefix}{k}"
        if key in _BY_PATH:
            out[key] = v
        elif key in _SECTIONS:
            if not isinstance(v, dict):
                raise ScenarioError(f"{source}: {key}: expected a mapping, got {v!r}")
            _flatten(v, key + ".", out, source)
        else:
            siblings = [p[len(prefix):].split(".")[0] for p in list(_BY_PATH) + list(_SECTIONS)
                        if p.startswith(prefix)]
            hint = difflib.get_close_matches(k, sorted(set(siblings)), n=1)
            raise ScenarioError(f"{source}: unknown key {key!r}"
                                + (f" (did you mean '{prefix}{hint[0]}'?)" if hint else ""))


def from_dict(data: Any, source: Path | None = None, base_dir: Path | None = None) -> Scenario:
    """Validate a parsed scenario mapping; raises :class:`ScenarioError` naming the key."""
    label = str(source) if source else "scenario"
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ScenarioError(f"{label}: expected a mapping at the top level, got "
                            f"{type(data).__name__}")
    flat: dict[str, Any] = {}
    _flatten(data, "", flat, label)
    values = {}
    for f in FIELDS:
        raw = flat.get(f.path, f.default)
        try:
            values[f.path] = f.check(f.path, raw)
        except ScenarioError as exc:
            raise ScenarioError(f"{label}: {exc}") from None
    if values["delays.type"] == "fixed" and values["delays.std_ms"]:
        raise ScenarioError(f"{label}: delays.std_ms is set but the delay is fixed "
                            "(use type: gaussian)")
    if values["delays.max_ms"] is not None and values["delays.max_ms"] < values["delays.mean_ms"]:
        raise ScenarioError(f"{label}: delays.max_ms is below delays.mean_ms")
    if values["attack.type"] != "none" and values["attack.start_s"] >= values["duration_s"]:
        raise ScenarioError(f"{label}: attack.start_s ({values['attack.start_s']:g}) is not before "
                            f"duration_s ({values['duration_s']:g})")
    if values["attack.stop_s"] is not None and values["attack.stop_s"] <= values["attack.start_s"]:
        raise ScenarioError(f"{label}: attack.stop_s is not after attack.start_s")
    if values["controller.open_loop"]:
        why = ("controller.enabled is true" if values["controller.enabled"] else
               "faults.inject is set (faults act on the control room's nodes)"
               if values["faults.inject"] or values["faults.nan_frame_s"] is not None else
               "ocpp.transport is websocket (the link is the CMS bridge's)"
               if values["ocpp.transport"] != "none" else
               "compare_no_mitigation is true" if values["compare_no_mitigation"] else "")
        if why:
            raise ScenarioError(f"{label}: controller.open_loop runs no control room, but {why}")
    from evshield_base.faults import parse_faults
    for f in parse_faults(values["faults.inject"]):
        where = f"{label}: faults.inject[{f.index}] ({f.kind})"
        if f.start_s >= values["duration_s"]:
            raise ScenarioError(f"{where}: starts at {f.start_s:g} s, not before duration_s")
        if f.kind == "stall" and values["ros.mode"] != "realtime":
            raise ScenarioError(f"{where}: a plant stall needs ros.mode realtime")
        if f.kind == "kill" and f["node"] == "grid_sim" and f["restart_after_s"] is not None:
            raise ScenarioError(f"{where}: the plant cannot be restarted (its state would be lost)")
    base = base_dir if base_dir is not None else (source.parent if source else Path.cwd())
    try:
        spec = _case_spec(values["plant.case"], base)
    except ScenarioError as exc:
        raise ScenarioError(f"{label}: {exc}") from None
    if values["attack.buses"] is not None:
        bad = [b for b in values["attack.buses"] if b not in spec.loads_mw]
        if bad:
            raise ScenarioError(f"{label}: attack.buses: bus {bad[0]} is not a load bus of the "
                                f"{spec.name} case ({', '.join(map(str, spec.loads_mw))})")
    if values["ocpp.station_faults"]:
        from cms_ocpp_bridge.link import station_ids
        known = station_ids(spec.ev_buses, values["ocpp.stations_per_bus"])
        for i, f in enumerate(values["ocpp.station_faults"]):
            if f["station"] not in known:
                raise ScenarioError(f"{label}: ocpp.station_faults[{i}].station: no station "
                                    f"{f['station']!r} (ids {known[0]} ... {known[-1]})")
        if values["ocpp.transport"] != "websocket":
            raise ScenarioError(f"{label}: ocpp.station_faults need ocpp.transport websocket")
    return Scenario(values, source, base)


def load(path: str | Path, check_files: bool = True) -> Scenario:
    """Read and validate a scenario file.

    ``check_files`` also checks that the model, case and gain file exist.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError(f"scenario file {path} does not exist") from None
    except OSError as exc:
        raise ScenarioError(f"cannot read scenario file {path}: {exc.strerror}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise ScenarioError(f"{path}: not valid YAML{where}: {problem}") from None
    sc = from_dict(data, path.resolve(), path.resolve().parent)
    if check_files:
        check_scenario_files(sc)
    return sc


def gain_file_exists(p: Path) -> bool:
    """A gain file is given by its stem, or by its arrays / sidecar file."""
    return p.exists() or any(p.with_name(p.name + ext).exists() for ext in (".npz", ".json"))


def _check_fault_generators(sc: Scenario, model_path: Path) -> None:
    """sync_loss faults name generators of the plant (checked against the linear model's outputs;
    the nonlinear plant checks them when it starts)."""
    faults = [f for f in sc.faults if f.kind == "sync_loss"]
    if not faults:
        return
    import re

    from offline_synthesis.linear import LinearModel
    try:
        outputs = list(LinearModel.load(model_path).output_names)
    except (OSError, ValueError, KeyError) as exc:
        raise ScenarioError(f"{sc.source}: plant.model: {model_path} is not a LinearModel: {exc}") from None
    names = {re.sub(r"^df_(.+)_Hz$", r"\1", n) for n in outputs} | set(outputs)
    for f in faults:
        for g in f["generators"]:
            if isinstance(g, int) and not 0 <= g < len(outputs) or isinstance(g, str) and g not in names:
                raise ScenarioError(f"{sc.source}: faults.inject[{f.index}].generators: no generator "
                                    f"{g!r} (the plant has {', '.join(sorted(names - set(outputs)))})")


def check_scenario_files(sc: Scenario) -> None:
    """Fail with one line when a referenced file is missing or the attack is not implemented."""
    try:
        from attacker_node.core import STRATEGIES
    except ImportError:
        STRATEGIES = None
    if STRATEGIES is not None and sc["attack.type"] not in STRATEGIES:
        raise ScenarioError(f"{sc.source}: attack.type: {sc['attack.type']!r} is not implemented "
                            f"by attacker_node (it has {', '.join(sorted(STRATEGIES))})")
    if sc["plant.type"] == "linear":
        p = sc.linear_model_path
        if not p.is_file():
            raise ScenarioError(f"{sc.source}: plant.model: {p} does not exist")
        _check_fault_generators(sc, p)
    elif not sc.case.andes_case.is_file():
        raise ScenarioError(f"{sc.source}: plant.case: {sc.case.andes_case} does not exist")
    needs_gain = sc["controller.enabled"] or sc["compare_no_mitigation"]
    if needs_gain:
        p = sc.resolve("controller.gain_file")
        if not gain_file_exists(p):
            raise ScenarioError(f"{sc.source}: controller.gain_file: {p} does not exist "
                                "(neither as given nor with .npz / .json)")


def schema_markdown() -> str:
    """The schema as a Markdown table (README)."""
    rows = ["| key | default | meaning |", "|---|---|---|"]
    for f in FIELDS:
        rows.append(f"| `{f.path}` | `{f.default!r}` | {f.help.replace('|', chr(92) + '|')} |")
    return "\n".join(rows)
