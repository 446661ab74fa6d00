"""defender node: PMU frames + state estimates in, per-channel EV command out.

Thin shell over :mod:`defender_node.core` (engagement, saturation, hold/ramp
fallbacks are documented there).  Exactly one command per PMU frame, with
that frame's stamp and seq.
"""

from __future__ import annotations

import os

# One BLAS thread: the per-frame matrices are small, and on a 2-core machine extra BLAS threads
# compete with the other nodes of the lock-step chain (measured: ANDES step 4.2 -> 3.2 ms/frame).
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np
from evshield_base import contract as ct
from rclpy.node import Node

from evshield_base import rosnode as ru
from evshield_base.auth import Authenticator
from evshield_base.faults import FaultSpecError, FrameFaults, faults_from_param
from .core import Defender, DefenderConfig, DefenderError
from offline_synthesis.gainfile import load_gain_file


class DefenderNode(Node):

    def __init__(self):
        super().__init__(ct.NODE_NAMES["defender_node"], **ru.NODE_OPTIONS)
        d = lambda *a: ru.declare(self, *a)  # noqa: E731
        gain_file = d("gain_file", "", "gain file (K, L, reduced model)")
        expected_case_hash = d("expected_case_hash", "", "disarm if the gain file is for another case ('' = any)")
        frame_period_s = d("frame_period_s", ct.FRAME_PERIOD_S, "PMU frame period, s")
        ev_buses = d("ev_buses", list(ct.EV_BUSES), "EV buses (command channel order)")
        threshold_hz = d("threshold_hz", 0.03, "engage when any |freq_dev_hz| exceeds this, Hz")
        release_hz = d("release_hz", -1.0, "release below this, Hz (< 0: threshold_hz / 2)")
        always_engaged = d("always_engaged", False, "engaged from the first frame, no threshold "
                                                    "(paper sections 4.3-4.8)")
        release_command_mw = d("release_command_mw", 5.0, "... and every |K x_hat| channel below this, MW")
        hold_time_s = d("hold_time_s", 2.0, "release conditions must last this long, s")
        ramp_time_s = d("ramp_time_s", 1.0, "ramp to zero over this, s")
        hold_frames = d("hold_frames", 10, "bad/missing input: hold the last command this many frames")
        stale_frames = d("stale_frames", 3, "no estimate for more frames than this: answer from PMU alone")
        max_age_frames = d("max_age_frames", 3, "ignore estimates older than this many frames")
        capacity_mw = d("ev_capacity_mw", [], "EV capacity per bus, MW ([] = ev_fleet_mw by load)")
        capacity_mvar = d("ev_capacity_mvar", [], "reactive capacity per bus, Mvar ([] = same as MW)")
        fleet_mw = d("ev_fleet_mw", ct.EV_FLEET_MW, "total EV fleet for the default capacity, MW")
        f_min_hz = d("f_min_hz", ct.F_MIN_HZ, "reject frames below this, Hz")
        f_max_hz = d("f_max_hz", ct.F_MAX_HZ, "reject frames above this, Hz")
        diag_period_s = d("diag_period_s", 1.0, "wall time between /diagnostics messages, s")
        faults = d("faults", "", "injected faults, JSON list (evshield_base.faults); this node "
                                 "applies the frame faults on topic ev_command")
        faults_seed = d("faults_seed", 0, "seed of the fault injection")

        try:
            self.cmd_faults = FrameFaults(faults_from_param(faults), "ev_command", frame_period_s,
                                          faults_seed)
        except FaultSpecError as exc:
            raise DefenderError(str(exc)) from None
        if not gain_file:
            raise DefenderError("parameter gain_file is required")
        n_ev = len(ev_buses)
        cap_p = np.asarray(capacity_mw, float) if capacity_mw else ct.default_ev_capacity_mw(ev_buses, fleet_mw)
        cap_q = np.asarray(capacity_mvar, float) if capacity_mvar else cap_p.copy()
        if cap_p.size != n_ev or cap_q.size != n_ev:
            raise DefenderError(f"ev_capacity_mw/ev_capacity_mvar need {n_ev} values (one per EV bus)")
        config = DefenderConfig(
            capacity_p_mw=cap_p, capacity_q_mvar=cap_q, frame_period_s=frame_period_s,
            threshold_hz=threshold_hz, release_hz=threshold_hz / 2 if release_hz < 0 else release_hz,
            release_command_mw=release_command_mw, hold_time_s=hold_time_s, ramp_time_s=ramp_time_s,
            hold_frames=hold_frames, stale_frames=stale_frames, max_age_frames=max_age_frames,
            f_min_hz=f_min_hz, f_max_hz=f_max_hz, always_engaged=always_engaged)
        g = load_gain_file(gain_file)
        disarm = ""
        if expected_case_hash and g.case_hash != expected_case_hash:
            disarm = f"gain file is for case {g.case_hash[:12]}, expected {expected_case_hash[:12]}"
        elif abs(g.frame_period_s - frame_period_s) > 1e-9:
            disarm = f"gain file is for frames of {g.frame_period_s} s, not {frame_period_s} s"
        self.core = Defender(g.K, config, disarm)
        if self.core.disarm_reason:
            self.get_logger().error(f"DISARMED, answering zeros: {self.core.disarm_reason}")
        self.names = list(ct.ev_channel_names(ev_buses))
        self.n_gen: int | None = None
        self.answer = ru.FrameAnswer(ru.publisher(self, ct.EV_COMMAND),
                                     Authenticator(ct.EV_COMMAND.name), self.cmd_faults)
        self.pub_diag = ru.publisher(self, ct.DIAGNOSTICS)
        ru.subscription(self, ct.PMU, self.pmu_callback)
        ru.subscription(self, ct.STATE_ESTIMATE, self.estimate_callback)
        self._msg = ct.msg_class(ct.EV_COMMAND)()
        self._stamp_ns = 0
        self._warned = dict(bad_frames=0, stale_answers=0, old_estimates=0, bad_estimates=0)
        self.create_timer(diag_period_s, self.diag_callback, clock=ru.steady_clock())
        engage = "always engaged" if always_engaged else f"threshold {threshold_hz} Hz"
        self.get_logger().info(f"defender: K {g.K.shape}, controller {g.controller!r}, "
                               f"{engage}, fleet {cap_p.sum():.0f} MW")

    def pmu_callback(self, msg) -> None:
        ru.trace("def_pmu_in", -1)
        try:
            frame = ct.unpack_pmu(msg, names=False)
        except ct.ContractError as exc:
            self.core.counters.bad_frames += 1
            self.get_logger().warning(f"PMU frame rejected: {exc}", throttle_duration_sec=1.0)
            return
        if self.answer.resend(frame.seq):
            return
        if frame.seq == self.core.newest_seq:
            return                            # sent again while its estimate is awaited
        if self.n_gen is None:
            self.n_gen = frame.f_hz.size      # generator count fixed by the first frame
        self._publish(self.core.on_pmu(frame.seq, frame.stamp_ns, frame.f_hz, frame.stat, self.n_gen))

    def estimate_callback(self, msg) -> None:
        ru.trace("def_est_in", -1)
        try:
            est = ct.unpack_state_estimate(msg, names=False)
        except ct.ContractError:
            self.core.counters.bad_estimates += 1
            return
        self._publish(self.core.on_estimate(est.seq, est.stamp_ns, est.values))

    def _publish(self, cmd) -> None:
        if cmd is None:
            return
        self._stamp_ns = cmd.stamp_ns
        ru.trace("def_cmd_out", cmd.seq)            # computed; packing and publishing follow
        self.answer.publish(cmd.seq, ct.pack_ev_command(cmd.seq, cmd.stamp_ns, cmd.u, cmd.flags,
                                                        self.names, self._msg))
        c = vars(self.core.counters)
        for key, seen in self._warned.items():
            if c[key] > seen:
                self._warned[key] = c[key]
                self.get_logger().warning(f"frame {cmd.seq}: {key.replace('_', ' ')} "
                                          f"(total {c[key]}), holding/ramping to zero",
                                          throttle_duration_sec=1.0)

    def diag_callback(self) -> None:
        c = self.core.counters
        level = 2 if self.core.disarm_reason else 1 if (c.bad_frames or c.stale_answers) else 0
        counters = dict(vars(c), mode=self.core.mode.value, disarmed=self.core.disarm_reason or "no",
                        **{f"cmd_{k}": v for k, v in self.cmd_faults.counters.items()},
                        **ru.node_counters(self))
        st = ct.pack_status(self.get_name(), self.core.mode.value, counters, level=level)
        self.pub_diag.publish(ct.pack_diagnostics(self._stamp_ns, [st]))


def main(args=None) -> int:
    return ru.run(DefenderNode, "defender", args)


if __name__ == "__main__":
    raise SystemExit(main())
