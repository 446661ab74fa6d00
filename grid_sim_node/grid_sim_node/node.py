"""grid_sim node: steps the plant, publishes /clock and PMU frames, applies EV and attack inputs.

Thin shell over :mod:`grid_sim_node.core`; the lock-step protocol and the run
start/end are described in :mod:`evshield_base.contract`.
"""

from __future__ import annotations

import os

# One BLAS thread: the per-frame matrices are small, and on a 2-core machine extra BLAS threads
# compete with the other nodes of the lock-step chain (measured: ANDES step 4.2 -> 3.2 ms/frame).
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import time

from evshield_base import contract as ct
from rclpy.node import Node

from evshield_base import rosnode as ru
from evshield_base.auth import Authenticator
from evshield_base.faults import PMU_KINDS, FaultSpecError, FrameFaults, faults_from_param
from .core import AndesPlant, GridSimConfig, GridSimCore, GridSimError, LinearPlant

PLANTS = ("andes", "linear")
#: A recorder's last pmu_recorded report older than this (wall s) is not waited for.
RECORDER_FRESH_S = 3.0


class GridSimNode(Node):
    """Publishes frame k, waits for its answers (or the deadline), integrates to k+1."""

    def __init__(self):
        super().__init__(ct.NODE_NAMES["grid_sim_node"], **ru.NODE_OPTIONS)
        d = lambda *a: ru.declare(self, *a)  # noqa: E731
        plant = d("plant", "andes", "'andes' (nonlinear GridCase) or 'linear' (full-order LinearModel)")
        pss = d("pss", True, "keep the power system stabilizers (andes plant)")
        case_path = d("case_path", "", "ANDES case file ('' = the project's default case)")
        linear_model_path = d("linear_model_path", "", "LinearModel .npz for plant 'linear'")
        frame_period_s = d("frame_period_s", ct.FRAME_PERIOD_S, "PMU frame period, s")
        end_time_s = d("end_time_s", 30.0, "time of the last frame, s")
        deadline_s = d("deadline_s", ct.LOCKSTEP_DEADLINE_S, "lock-step: wall time to wait for a frame's answers, s")
        self.resend_limit = d("resend_limit", 1, "lock-step: times a frame is sent again before "
                                                 "going on without its answers")
        self.realtime = d("realtime", False, "pace frames to the wall clock instead of lock-step")
        self.expect_ev = d("expect_ev", True, "lock-step waits for applied EV set-points")
        self.expect_attack = d("expect_attack", True, "lock-step waits for the attacker's answer")
        ev_buses = d("ev_buses", list(ct.EV_BUSES), "EV load buses (P, Q channel order)")
        attack_buses = d("attack_buses", list(ct.ATTACK_BUSES), "attack load buses")
        quantum_s = d("effect_quantum_s", 0.001, "effect times are rounded up to this sub-step, s")
        input_timing = d("input_timing", "average", "inputs taking effect inside a frame: 'exact' "
                         "(split the integration at each effect time) or 'average' (one step, "
                         "time-averaged inputs)")
        inject_nan_seq = d("inject_nan_seq", -1, "test hook: frame whose frequencies are NaN (-1 off)")
        inject_nan_invalid = d("inject_nan_invalid", False, "test hook: also flag that frame invalid in STAT")
        events = d("events", [""], "topology events, e.g. 'trip_line 4 5 at 10.0', "
                                   "'trip_generator 38 at 10.0' (andes plant)")
        self.wait_for_start = d("wait_for_start", True, "wait for 'start' on /evshield/run_control")
        self.min_subscribers = d("min_subscribers", 2, "PMU subscribers required before starting")
        self.start_settle_s = d("start_settle_s", 0.2, "wall time between graph ready and frame 0, s")
        self.start_timeout_s = d("start_timeout_s", 0.0, "give up (status failed, exit 1) after this, s; 0 = never")
        self.exit_on_finish = d("exit_on_finish", True, "exit 0 after the last frame")
        self.finish_linger_s = d("finish_linger_s", 0.5, "wall time between 'finished' and exit, s")
        self.finish_drain_s = d("finish_drain_s", 15.0, "after 'finished', stay at most this long "
                                "(wall s) while a recorder that reported in the last 3 s holds fewer "
                                "PMU messages than were published; 0 = never")
        self.status_period_s = d("status_period_s", 1.0, "sim time between run_status messages, s")
        diag_period_s = d("diag_period_s", 1.0, "wall time between /diagnostics messages, s")
        expiry_ramp_s = d("expiry_ramp_s", 0.5, "an EV set-point past its validity ramps to zero "
                                                "over this, s")
        absent_after = d("absent_after", 3, "lock-step: stop waiting for a source that missed this "
                                            "many frames in a row (until it answers again)")
        self.recorder_max_lag = d("recorder_max_lag_frames", 500, "lock-step: wait while a recorder "
                                  "(a node reporting pmu_recorded in /diagnostics) is more than this "
                                  "many PMU messages behind (its queue holds 1000); 0 = never")
        trip_band_hz = d("trip_band_hz", list(ct.TRIP_BAND_HZ), "the run ends at the first frame "
                         "whose generator frequency is outside [low, high], Hz ([0, 0]: never)")
        faults = d("faults", "", "injected faults, JSON list (evshield_base.faults); this node "
                                 "applies PMU frame faults and sync_loss / out_of_range / stale")
        faults_seed = d("faults_seed", 0, "seed of the fault injection")

        try:
            fault_list = faults_from_param(faults)
        except FaultSpecError as exc:
            raise GridSimError(str(exc)) from None
        self.pmu_faults = FrameFaults(fault_list, "pmu", frame_period_s, faults_seed)
        if plant not in PLANTS:
            raise GridSimError(f"plant must be one of {PLANTS}, got {plant!r}")
        if not deadline_s > 0:
            raise GridSimError(f"deadline_s must be > 0, got {deadline_s}")
        if self.resend_limit < 0:
            raise GridSimError("resend_limit must be >= 0")
        if self.min_subscribers < 0:
            raise GridSimError("min_subscribers must be >= 0")
        self.deadline_s = deadline_s
        config = GridSimConfig(frame_period_s=frame_period_s, end_time_s=end_time_s,
                               effect_quantum_s=quantum_s, input_timing=input_timing,
                               ev_buses=tuple(ev_buses),
                               attack_buses=tuple(attack_buses), inject_nan_seq=inject_nan_seq,
                               inject_nan_invalid=inject_nan_invalid,
                               events=tuple(e for e in events if e.strip()),
                               expiry_ramp_s=expiry_ramp_s, absent_after=absent_after,
                               sources=tuple(src for src, on in (("ev", self.expect_ev),
                                                                 ("attack", self.expect_attack))
                                             if on),
                               pmu_faults=tuple(f for f in fault_list if f.kind in PMU_KINDS),
                               trip_band_hz=tuple(trip_band_hz) if any(trip_band_hz) else ())
        if plant == "linear":
            if not linear_model_path:
                raise GridSimError("plant 'linear' needs linear_model_path")
            from offline_synthesis.linear import LinearModel
            model = LinearModel.load(linear_model_path)
            p = LinearPlant(model, config.quantum_ns, config.frame_period_ns)
        else:
            p = AndesPlant(case_path, pss, config.ev_buses, config.attack_buses)
        self.core = GridSimCore(p, config)
        self.ev_names = list(ct.ev_channel_names(config.ev_buses))
        self.gen_names = list(self.core.gen_names)
        self.status_every = max(1, int(round(self.status_period_s / frame_period_s)))

        self.pub_clock = ru.publisher(self, ct.CLOCK)
        self.pub_pmu = ru.publisher(self, ct.PMU)
        self.pub_status = ru.publisher(self, ct.RUN_STATUS)
        self.pub_diag = ru.publisher(self, ct.DIAGNOSTICS)
        self.auth = {ct.EV_APPLIED.name: Authenticator(ct.EV_APPLIED.name),
                     ct.ATTACK.name: Authenticator(ct.ATTACK.name)}
        ru.subscription(self, ct.EV_APPLIED, self.applied_callback)
        ru.subscription(self, ct.ATTACK, self.attack_callback)
        ru.subscription(self, ct.RUN_CONTROL, self.control_callback)
        if (self.recorder_max_lag > 0 and not self.realtime) or self.finish_drain_s > 0:
            ru.subscription(self, ct.DIAGNOSTICS, self.diagnostics_callback)
        self._recorded: dict[str, tuple[int, float]] = {}   # recorder -> (count, when), monotonic s
        self._clock_msg = ct.msg_class(ct.CLOCK)()

        self.state = "waiting"
        self.exit_code = 0
        self._start_requested = not self.wait_for_start
        self._stop_requested = False
        self._ready_since: float | None = None
        self._created = time.monotonic()
        self._frame_sent = 0.0
        self._resends = 0               # times the current frame was sent again
        self._finished_at: float | None = None
        self._t_first = 0.0
        self._frame_wall_s = 0.0          # summed wall time per frame, for the overhead figure
        self._frame_cpu_s = 0.0           # ... and this thread's CPU time over the same spans
        self.publish_status()
        clock = ru.steady_clock()
        poll = min(0.02, deadline_s / 5)
        self.create_timer(poll, self.poll_callback, clock=clock)
        # created stopped and started by start(): a running timer due when start() resets it
        # has its call already queued in the events executor, which then fires at once (frame 1
        # 0.9-1.5 ms after frame 0 in half the runs; a stopped timer cannot be due)
        self._frame_timer = (self.create_timer(frame_period_s, self.realtime_callback, clock=clock,
                                               autostart=False)
                             if self.realtime else None)
        self.create_timer(diag_period_s, self.diag_callback, clock=clock)
        self.get_logger().info(
            f"plant {plant}, {len(self.gen_names)} generators, {config.n_frames} frames of "
            f"{frame_period_s * 1e3:g} ms, {'realtime' if self.realtime else 'lock-step'}")

    # ----------------------------------------------------------- callbacks
    def diagnostics_callback(self, msg) -> None:
        """A recorder's count of recorded PMU messages (back-pressure, lock-step)."""
        for st in msg.status:
            name, _, _, values = ct.unpack_status(st)
            got = values.get("pmu_recorded", "")
            if got.isdigit():
                self._recorded[name] = (int(got), time.monotonic())

    def recorder_behind(self, max_lag: int) -> bool:
        """Is a recorder that reported in the last 3 s more than ``max_lag`` PMU messages
        behind?  (A reliable keep-last queue drops its oldest message when the reader is a
        whole queue behind, and the messages a reader has not taken when their writer's
        process ends are lost; a recorder that stopped reporting is not waited for.)"""
        if not self._recorded:
            return False
        now, sent = time.monotonic(), self.core.counters.pmu_published
        return any(now - at < RECORDER_FRESH_S and sent - count > max_lag
                   for count, at in self._recorded.values())

    def applied_callback(self, msg) -> None:
        ru.trace("grid_applied_in", self.core.seq)
        self._offer(msg, self.core.offer_ev, ct.EV_APPLIED.name)

    def attack_callback(self, msg) -> None:
        ru.trace("grid_attack_in", self.core.seq)
        self._offer(msg, self.core.offer_attack, ct.ATTACK.name)

    def _offer(self, msg, offer, topic: str) -> None:
        if not self.auth[topic].check(msg):
            self.core.counters.forged_refused += 1
            self.get_logger().warning(f"{topic}: message with a wrong authenticity tag refused",
                                      throttle_duration_sec=1.0)
            return
        what = topic
        try:
            inp = ct.unpack_plant_input(msg, names=False)
        except ct.ContractError as exc:
            self.core.counters.rejected_inputs += 1
            self.get_logger().warning(f"{what} rejected: {exc}", throttle_duration_sec=1.0)
            return
        offer(inp)
        self._maybe_advance()

    def control_callback(self, msg) -> None:
        if msg.data == "start":
            self._start_requested = True
        elif msg.data == "stop":
            self._stop_requested = True
            if self.state == "running":
                self.finish("stopped")
        else:
            self.get_logger().warning(f"unknown run_control {msg.data!r} ignored")

    def poll_callback(self) -> None:
        now = time.monotonic()
        self._maybe_advance()             # every source absent: nothing else calls it
        if self.state == "waiting":
            if self._start_requested and self._graph_ready():
                if self._ready_since is None:
                    self._ready_since = now
                elif now - self._ready_since >= self.start_settle_s:
                    self.start()
            else:
                self._ready_since = None
                if self.start_timeout_s > 0 and now - self._created > self.start_timeout_s:
                    self.state = "failed"
                    self.exit_code = 1
                    self.publish_status(level=2, note="graph not ready before start_timeout_s")
                    self.get_logger().error("graph not ready before start_timeout_s")
                    self._finished_at = now
        elif self.state == "running" and not self.realtime:
            if now - self._frame_sent > self.deadline_s:
                resend = self._resends < self.resend_limit
                self.get_logger().warning(
                    f"frame {self.core.seq}: answers missing after {self.deadline_s} s "
                    f"(ev={'ok' if self.core.answered(True, False) else 'missing'}, "
                    f"attack={'ok' if self.core.answered(False, True) else 'missing'}); "
                    + ("sending it again" if resend else "going on without them"))
                if resend:
                    self._resends += 1
                    self.core.counters.resent_frames += 1
                    self.publish_frame()
                else:
                    self.advance(complete=False)

    def realtime_callback(self) -> None:
        if self.state == "running":
            self.advance(complete=self.core.answered())

    def diag_callback(self) -> None:
        counters = dict(vars(self.core.counters), state=self.state, seq=self.core.seq,
                        **{f"pmu_{k}": v for k, v in self.pmu_faults.counters.items()},
                        **ru.node_counters(self))
        st = ct.pack_status(self.get_name(), self.state, counters,
                            level=1 if self.core.counters.missed_deadlines else 0)
        self.pub_diag.publish(ct.pack_diagnostics(self.core.t_ns, [st]))

    # --------------------------------------------------------------- run
    def _graph_ready(self) -> bool:
        if self.pub_pmu.get_subscription_count() < self.min_subscribers:
            return False
        if self.expect_ev and self.count_publishers(ct.EV_APPLIED.name) < 1:
            return False
        if self.expect_attack and self.count_publishers(ct.ATTACK.name) < 1:
            return False
        return True

    def start(self) -> None:
        self.state = "running"
        self._t_first = time.monotonic()
        self.publish_status()
        self.get_logger().info("run started")
        if self._frame_timer is not None:
            self._frame_timer.reset()       # starts it: frame 0 gets a whole period for its answers too
        self.publish_frame()

    def _maybe_advance(self) -> None:
        if self.state != "running" or not self.core.answered():
            return
        if self.realtime:
            self._finish_step()             # in the frame's slack, after its answers
        elif self.recorder_max_lag > 0 and self.recorder_behind(self.recorder_max_lag):
            self.core.counters.recorder_waits += 1
            self._frame_sent = time.monotonic()          # answered: no resend while waiting
        else:
            self.advance(complete=True)

    def advance(self, complete: bool) -> None:
        while True:
            if self.core.done:
                if not complete:
                    self.core.counters.missed_deadlines += 1
                self.finish(self.end_note())
                return
            t0 = self._integration_start()
            try:
                self.core.step(complete=complete)
            except ValueError as exc:       # the plant failed (e.g. ANDES did not converge)
                self.state = "failed"
                self.exit_code = 2
                self.publish_status(level=2, note=f"plant failed: {exc}")
                self.get_logger().error(f"plant failed at t = {self.core.t_ns / ct.NS_PER_S:.3f} s: {exc}")
                self._finished_at = time.monotonic()
                return
            self._integration_end(t0)
            self._resends = 0
            self.publish_frame()
            if not self.realtime:
                self._finish_step()         # lock-step: while the frame travels
            if self.realtime and self.core.done:
                self.finish(self.end_note())
            # lock-step: a withheld frame reached nobody, so nobody answers it: go on now
            if self.realtime or not self.core.withheld:
                return
            complete = True

    def _finish_step(self) -> None:
        """The plant's rest of the step that made the frame (``GridSimCore.finish_step``);
        otherwise the next step does it first."""
        t0 = self._integration_start()
        self.core.finish_step()
        self._integration_end(t0)

    @staticmethod
    def _integration_start() -> tuple[float, float]:
        return time.monotonic(), time.thread_time()

    def _integration_end(self, t0: tuple[float, float]) -> None:
        """Add the plant's integration since ``t0`` (:meth:`_integration_start`): wall time
        (``plant_wall_s``, which includes any time another thread held the core) and this
        thread's CPU time (``plant_cpu_s``, which does not), s."""
        self._frame_wall_s += time.monotonic() - t0[0]
        self._frame_cpu_s += time.thread_time() - t0[1]

    def publish_frame(self) -> None:
        seq, t_ns, f_hz, stat = self.core.frame()
        ru.trace("grid_pmu_out", seq)       # before packing and publishing: a hop includes them
        msg = ct.pack_pmu(seq, t_ns, f_hz, stat, self.gen_names)
        if self.pmu_faults:
            out, on_time = self.pmu_faults.send(seq, msg)
            if not on_time and not self.core.withheld:
                self.core.withhold()
            for m in out:
                self.pub_pmu.publish(m)
            self.core.counters.pmu_published += len(out)
        else:
            self.pub_pmu.publish(msg)
            self.core.counters.pmu_published += 1
        # /clock after the frame: only the recorder reads it, and publishing it first held the
        # frame back by 0.14 ms (bench/bench_profile.py)
        self.pub_clock.publish(ct.pack_clock(self.core.t_ns, self._clock_msg))
        self._frame_sent = time.monotonic()
        if seq % self.status_every == 0:
            self.publish_status()

    def end_note(self) -> str:
        """'finished', or where the frequency left the trip band (the run ends there)."""
        seq = self.core.counters.left_band_frame
        if seq < 0:
            return "finished"
        low, high = self.core.config.trip_band_hz
        return (f"unstable: the frequency left the {low:g}-{high:g} Hz trip band at frame {seq} "
                f"(t = {seq * self.core.period_ns / ct.NS_PER_S:.2f} s); run ended there")

    def finish(self, note: str) -> None:
        if self.state != "running":
            return
        self.state = "finished"
        self.publish_status(note=note)
        self.diag_callback()
        c = self.core.counters
        wall = time.monotonic() - self._t_first
        self.get_logger().info(
            f"{note} at t = {self.core.t_ns / ct.NS_PER_S:.3f} s: {c.frames} frames in {wall:.2f} s wall "
            f"({self.core.t_ns / ct.NS_PER_S / max(wall, 1e-9):.2f}x real time), "
            f"{c.missed_deadlines} missed deadlines")
        self._finished_at = time.monotonic()

    def publish_status(self, level: int | None = None, note: str = "") -> None:
        c = self.core.counters
        wall = time.monotonic() - self._t_first if self.state != "waiting" else 0.0
        counters = dict(seq=self.core.seq, t_s=f"{self.core.t_ns / ct.NS_PER_S:.6f}",
                        wall_s=f"{wall:.3f}", plant_wall_s=f"{self._frame_wall_s:.3f}",
                        plant_cpu_s=f"{self._frame_cpu_s:.3f}", **vars(c))
        if note:
            counters["note"] = note
        if level is None:
            level = 1 if c.missed_deadlines else 0
        self.pub_status.publish(ct.pack_status(self.get_name(), self.state, counters, level=level))

    def keep_going(self) -> bool:
        if self._finished_at is None:
            return True
        if self.state == "finished" and not self.exit_on_finish:
            return True
        since = time.monotonic() - self._finished_at
        # the frames a lagging recorder has not taken yet die with this process
        return since < self.finish_linger_s or (since < self.finish_drain_s
                                                and self.recorder_behind(0))


def main(args=None) -> int:
    return ru.run(GridSimNode, "grid_sim", args, keep_going=GridSimNode.keep_going)


if __name__ == "__main__":
    raise SystemExit(main())
