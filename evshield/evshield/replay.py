"""Replay a recorded run, and re-evaluate another controller on its PMU frames.

Timeline (:func:`timeline`, pure)
    Each message of the bag, in recorded order, gets the sim time of the
    last ``/clock`` before it (messages before the first tick get the first
    tick's time).  :class:`Republisher` sends them at ``sim time / rate`` of
    wall time after the start, ``/clock`` included, so nodes run with
    ``use_sim_time`` follow the recorded clock.

Evaluation (:func:`evaluate`, no ROS)
    The recorded PMU frames are fed, frame by frame, to the observer and
    defender *cores* (``observer_node.core``, ``defender_node.core``: the same
    code the nodes run) built from another gain file; the observer's input
    ``u`` is the recorded defender command of each frame (what the plant
    really received), or the new controller's own command
    (``observer_input="new"``).  The new commands are compared with the
    recorded ones: per-channel RMS and max difference and the engagement
    flags.  This is open loop: the plant is not re-simulated.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Callable, Iterable, Iterator

import numpy as np
import yaml

from evshield_base import contract

from .launcher import dds_env
from .recorder_core import bag_custom_data, iter_raw

#: topics not replayed by default (each run's own housekeeping)
DEFAULT_EXCLUDE = ("/rosout", "/parameter_events", contract.RUN_CONTROL.name)


class ReplayError(ValueError):
    """The bag cannot be replayed or evaluated."""


@dataclasses.dataclass(frozen=True)
class Entry:
    """One message on the replay timeline: sim ns, topic, type, CDR bytes."""

    sim_ns: int
    topic: str
    msgtype: str
    data: bytes


def timeline(bag_dir: str | Path, include: Iterable[str] | None = None,
             exclude: Iterable[str] = DEFAULT_EXCLUDE) -> list[Entry]:
    """The bag's messages with the sim time each was published at.

    Raises
    ------
    ReplayError
        If the bag has no ``/clock``.
    """
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    inc = set(include) if include else None
    exc = set(exclude)
    entries: list[tuple[int | None, str, str, bytes]] = []
    sim: int | None = None
    first: int | None = None
    for topic, msgtype, _, data in iter_raw(bag_dir):
        if topic == contract.CLOCK.name:
            sim = contract.unpack_clock(ts.deserialize_cdr(data, msgtype))
            first = sim if first is None else first
        if (inc is not None and topic not in inc) or topic in exc:
            continue
        entries.append((sim, topic, msgtype, data))
    if first is None:
        raise ReplayError(f"{bag_dir}: the bag has no {contract.CLOCK.name}: no timeline to follow")
    return [Entry(first if s is None else s, t, m, d) for s, t, m, d in entries]


def schedule(entries: list[Entry], rate: float) -> Iterator[tuple[float, Entry]]:
    """``(wall offset s, entry)``: sim time from the first entry, divided by ``rate``."""
    if not rate > 0:
        raise ReplayError(f"rate must be > 0, got {rate}")
    if not entries:
        return
    t0 = entries[0].sim_ns
    for e in entries:
        yield (e.sim_ns - t0) / 1e9 / rate, e


# --------------------------------------------------------------------------- republishing

class Republisher:
    """Publish a timeline on ROS (raw CDR), paced to the wall clock.

    Parameters
    ----------
    domain_id : int
    entries : list of Entry
    qos : dict topic -> rclpy QoSProfile (default: the contract's, else reliable depth 10)
    """

    def __init__(self, domain_id: int, entries: list[Entry], qos: dict | None = None):
        import os

        dds_env(domain_id, os.environ)
        import rclpy
        from rclpy.context import Context
        from rclpy.qos import QoSProfile
        from rclpy.signals import SignalHandlerOptions

        from .recorder import message_class

        self._rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context, domain_id=int(domain_id),
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("evshield_replay", context=self.context)
        self.entries = entries
        by_name = {t.name: t for t in contract.TOPICS}
        self.pubs = {}
        for e in entries:
            if e.topic in self.pubs:
                continue
            if qos and e.topic in qos:
                q = qos[e.topic]
            elif e.topic in by_name:
                q = contract.qos_profile(by_name[e.topic])
            else:
                q = QoSProfile(depth=10)
            self.pubs[e.topic] = self.node.create_publisher(message_class(e.msgtype), e.topic, q)

    def wait_subscribers(self, topic: str, n: int, timeout_s: float) -> None:
        """Spin until ``topic``'s publisher has ``n`` matched subscribers."""
        from rclpy.executors import SingleThreadedExecutor

        pub = self.pubs.get(topic)
        if pub is None:
            raise ReplayError(f"{topic} is not in the replayed bag")
        ex = SingleThreadedExecutor(context=self.context)
        ex.add_node(self.node)
        t0 = time.monotonic()
        while pub.get_subscription_count() < n:
            if time.monotonic() - t0 > timeout_s:
                raise ReplayError(f"{topic}: {pub.get_subscription_count()} of {n} subscribers "
                                  f"after {timeout_s:g} s")
            ex.spin_once(timeout_sec=0.05)
        ex.remove_node(self.node)

    def run(self, rate: float = 1.0, progress: Callable[[float, float], None] | None = None) -> int:
        """Publish every entry on time; returns the number published."""
        n = 0
        end = self.entries[-1].sim_ns / 1e9 if self.entries else 0.0
        t_start = time.monotonic()
        last_note = 0.0
        for offset, e in schedule(self.entries, rate):
            delay = t_start + offset - time.monotonic()
            if delay > 0:
                time.sleep(delay)   # pacing to the recorded timeline (not a discovery wait)
            self.pubs[e.topic].publish(e.data)
            n += 1
            if progress and time.monotonic() - last_note > 0.2:
                progress(e.sim_ns / 1e9, end)
                last_note = time.monotonic()
        if progress:
            progress(end, end)
        return n

    def close(self, ack_timeout_s: float = 2.0) -> None:
        """Wait until reliable subscribers acknowledged the last messages, then shut down."""
        from rclpy.duration import Duration

        for pub in self.pubs.values():
            pub.wait_for_all_acked(Duration(seconds=ack_timeout_s))
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


# --------------------------------------------------------------------------- evaluation

@dataclasses.dataclass
class Evaluation:
    """How a controller's commands differ from the recorded ones on the same frames.

    Attributes
    ----------
    names : tuple              EV channel names (P3, Q3, ...)
    frames : int               frames compared
    rms : (2 n_ev,) ndarray    RMS difference per channel, MW / Mvar
    max_abs : (2 n_ev,)        max |difference| per channel
    rec_rms, new_rms : (2 n_ev,)  RMS of each command itself
    engaged_recorded, engaged_new : int   frames flagged engaged
    engagement_mismatch : int  frames where the two disagree
    first_engaged_recorded_s, first_engaged_new_s : float or None
    missing : int              recorded commands with no new command (or vice versa)
    controller : str           the new gain file's controller name
    """

    names: tuple[str, ...]
    frames: int
    rms: np.ndarray
    max_abs: np.ndarray
    rec_rms: np.ndarray
    new_rms: np.ndarray
    engaged_recorded: int
    engaged_new: int
    engagement_mismatch: int
    first_engaged_recorded_s: float | None
    first_engaged_new_s: float | None
    missing: int
    controller: str

    def per_bus(self) -> list[tuple[str, float, float, float, float]]:
        """(bus, P rms, P max, Q rms, Q max) rows."""
        rows = []
        for i in range(0, len(self.names), 2):
            rows.append((self.names[i][1:], float(self.rms[i]), float(self.max_abs[i]),
                         float(self.rms[i + 1]), float(self.max_abs[i + 1])))
        return rows

    def to_dict(self) -> dict:
        return {"frames": self.frames, "controller": self.controller, "missing": self.missing,
                "per_bus": [dict(zip(("bus", "p_rms_mw", "p_max_mw", "q_rms_mvar", "q_max_mvar"),
                                     r)) for r in self.per_bus()],
                "engaged_frames": {"recorded": self.engaged_recorded, "new": self.engaged_new,
                                   "mismatch": self.engagement_mismatch},
                "first_engaged_s": {"recorded": self.first_engaged_recorded_s,
                                    "new": self.first_engaged_new_s}}

    def format(self) -> str:
        lines = [f"{'bus':>5}{'P rms MW':>12}{'P max MW':>12}{'Q rms Mvar':>13}{'Q max Mvar':>13}"]
        for bus, prms, pmax, qrms, qmax in self.per_bus():
            lines.append(f"{bus:>5}{prms:>12.4f}{pmax:>12.4f}{qrms:>13.4f}{qmax:>13.4f}")
        lines.append(f"overall RMS difference {float(np.sqrt(np.mean(self.rms ** 2))):.4f}, "
                     f"max {float(self.max_abs.max()) if self.max_abs.size else 0.0:.4f} "
                     f"over {self.frames} frames")

        def when(t):
            return "never" if t is None else f"{t:.2f} s"
        lines.append(f"engaged frames: recorded {self.engaged_recorded}, new {self.engaged_new}, "
                     f"disagreeing {self.engagement_mismatch}; first engagement recorded "
                     f"{when(self.first_engaged_recorded_s)}, new {when(self.first_engaged_new_s)}")
        if self.missing:
            lines.append(f"{self.missing} frames have a command on one side only")
        return "\n".join(lines)


def _defender_params(bag_dir: Path) -> dict:
    """The recorded run's defender parameters (``<run>/params/defender.yaml``), if present."""
    p = Path(bag_dir).parent / "params" / "defender.yaml"
    if not p.is_file():
        return {}
    data = yaml.safe_load(p.read_text()) or {}
    for v in data.values():
        if isinstance(v, dict) and "ros__parameters" in v:
            return dict(v["ros__parameters"])
    return {}


def build_cores(gain_file: str | Path, frame_period_s: float, defender_params: dict | None = None,
                expected_case_hash: str | None = None):
    """The observer and defender cores for ``gain_file``, configured like the nodes build them
    (``expected_case_hash``: the gain file must be for that case, else a one-line
    :class:`offline_synthesis.errors.GainFileError`)."""
    from defender_node.core import Defender, DefenderConfig
    from observer_node.core import ObserverMatrices, StateObserver
    from offline_synthesis.gainfile import load_gain_file

    dp = dict(defender_params or {})
    g = load_gain_file(gain_file, expected_case_hash)
    if abs(g.frame_period_s - frame_period_s) > 1e-9:
        raise ReplayError(f"gain file is for frames of {g.frame_period_s} s, the bag's frames "
                          f"are {frame_period_s} s apart")
    buses = dp.get("ev_buses") or list(contract.EV_BUSES)
    cap_p = np.asarray(dp["ev_capacity_mw"], float) if dp.get("ev_capacity_mw") else \
        contract.default_ev_capacity_mw(buses, dp.get("ev_fleet_mw", contract.EV_FLEET_MW))
    cap_q = np.asarray(dp["ev_capacity_mvar"], float) if dp.get("ev_capacity_mvar") else cap_p.copy()
    thr = float(dp.get("threshold_hz", 0.03))
    rel = float(dp.get("release_hz", -1.0))
    keys = ("release_command_mw", "hold_time_s", "ramp_time_s", "hold_frames", "stale_frames",
            "max_age_frames")
    cfg = DefenderConfig(capacity_p_mw=cap_p, capacity_q_mvar=cap_q, frame_period_s=frame_period_s,
                         threshold_hz=thr, release_hz=thr / 2 if rel < 0 else rel,
                         always_engaged=bool(dp.get("always_engaged", False)),
                         **{k: dp[k] for k in keys if k in dp})
    mats = ObserverMatrices.from_discrete(g.Ad_obs, g.Bd_obs, g.Ld_obs, g.C_obs)
    return StateObserver(mats), Defender(g.K, cfg), g


def evaluate(bag_dir: str | Path, gain_file: str | Path, *, observer_input: str = "recorded",
             defender_params: dict | None = None,
             progress: Callable[[int, int], None] | None = None) -> Evaluation:
    """Re-run observer + defender cores with ``gain_file`` on the bag's PMU frames.

    Parameters
    ----------
    observer_input : {"recorded", "new"}
        The ``u`` fed back to the observer: the recorded command of each frame
        (default: what the plant received) or the new controller's own.
    defender_params : dict, optional
        Defender settings (threshold, capacities, ...); default: the recorded
        run's ``params/defender.yaml`` next to the bag, else the node defaults.
    """
    from rosbags.typesys import Stores, get_typestore

    if observer_input not in ("recorded", "new"):
        raise ReplayError(f"observer_input must be 'recorded' or 'new', got {observer_input!r}")
    bag_dir = Path(bag_dir)
    ts = get_typestore(Stores.ROS2_JAZZY)
    frames: dict[int, contract.PmuFrame] = {}
    recorded: dict[int, contract.StampedVector] = {}
    names: tuple[str, ...] = ()
    for topic, msgtype, _, data in iter_raw(bag_dir, {contract.PMU.name, contract.EV_COMMAND.name}):
        msg = ts.deserialize_cdr(data, msgtype)
        if topic == contract.PMU.name:
            fr = contract.unpack_pmu(msg, names=False)
            frames[fr.seq] = fr
        else:
            c = contract.unpack_ev_command(msg, names=not names)
            names = names or c.names
            recorded[c.seq] = c
    if len(frames) < 2:
        raise ReplayError(f"{bag_dir}: fewer than two PMU frames recorded")
    seqs = sorted(frames)
    period = (frames[seqs[1]].stamp_ns - frames[seqs[0]].stamp_ns) / (seqs[1] - seqs[0]) / 1e9
    dp = defender_params if defender_params is not None else _defender_params(bag_dir)
    # a bag recorded on a grid case (its metadata's case_hash) takes gain files for that case only
    case = bag_custom_data(bag_dir).get("case_hash") or None
    obs, dfd, g = build_cores(gain_file, round(period, 9), dp, case)
    n_gen = frames[seqs[0]].f_hz.size
    new: dict[int, object] = {}
    for i, seq in enumerate(seqs):
        fr = frames[seq]
        # the observer's input for the previous frame (lazy time update, as in the node)
        prev = seq - 1
        if prev in recorded and observer_input == "recorded":
            obs.on_command(prev, recorded[prev].values)
        elif prev in new and observer_input == "new":
            obs.on_command(prev, new[prev].u)
        x = obs.on_frame(seq, fr.f_hz, fr.stat)
        cmd = dfd.on_pmu(seq, fr.stamp_ns, fr.f_hz, fr.stat, n_gen)
        if cmd is None and x is not None:
            cmd = dfd.on_estimate(seq, fr.stamp_ns, x)
        if cmd is not None:
            new[cmd.seq] = cmd
        if progress and i % 500 == 0:
            progress(i, len(seqs))
    if not recorded:
        raise ReplayError(f"{bag_dir}: no EV command recorded (an open-loop run, "
                          "controller.open_loop, has no defender): nothing to compare with")
    both = sorted(set(recorded) & set(new))
    missing = len(set(recorded) ^ set(new))
    if not both:
        raise ReplayError(f"{bag_dir}: no frame has both a recorded and a new command")
    R = np.vstack([recorded[s].values for s in both])
    N = np.vstack([new[s].u for s in both])
    if R.shape != N.shape:
        raise ReplayError(f"recorded commands have {R.shape[1]} channels, the new controller "
                          f"{N.shape[1]}")
    D = N - R
    eng_r = np.array([contract.command_engaged(recorded[s]) for s in both])
    eng_n = np.array([bool(int(new[s].flags[0]) & contract.CMD_ENGAGED) for s in both])
    t = np.array([frames[s].stamp_ns / 1e9 if s in frames else np.nan for s in both])

    def first(mask):
        return float(t[np.argmax(mask)]) if mask.any() else None
    return Evaluation(
        names=names or contract.ev_channel_names(), frames=len(both),
        rms=np.sqrt(np.mean(D ** 2, axis=0)), max_abs=np.abs(D).max(axis=0),
        rec_rms=np.sqrt(np.mean(R ** 2, axis=0)), new_rms=np.sqrt(np.mean(N ** 2, axis=0)),
        engaged_recorded=int(eng_r.sum()), engaged_new=int(eng_n.sum()),
        engagement_mismatch=int((eng_r != eng_n).sum()),
        first_engaged_recorded_s=first(eng_r), first_engaged_new_s=first(eng_n),
        missing=missing, controller=g.controller)
