"""observer node: PMU frames (+ the defender's commands) in, state estimate x_hat out.

Thin shell over :mod:`observer_node.core`.  The estimate for frame k is
published with frame k's stamp and seq.  The time update into frame k needs
the command for frame k-1; if it has not arrived when frame k does, the frame
waits for it until the next frame (or frame k sent again) comes, at most
``input_wait_s`` (wall), then goes on with the last known command (counted as
``missing_inputs``).  It does not wait when frame k-1 came twice: the plant sent
it again because its answers went missing, so its command is lost.  In lock-step the
launcher makes ``input_wait_s`` longer than the plant's deadline: the plant then
ends every wait, and a stalled defender cannot change an estimate.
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
from .core import ObserverError, ObserverMatrices, StateObserver
from offline_synthesis.gainfile import load_gain_file


class ObserverNode(Node):

    def __init__(self):
        super().__init__(ct.NODE_NAMES["observer_node"], **ru.NODE_OPTIONS)
        d = lambda *a: ru.declare(self, *a)  # noqa: E731
        gain_file = d("gain_file", "", "gain file (K, L, reduced model)")
        expected_case_hash = d("expected_case_hash", "", "reject a gain file for another case ('' = any)")
        frame_period_s = d("frame_period_s", ct.FRAME_PERIOD_S, "PMU frame period, s (must match the gain file)")
        ev_buses = d("ev_buses", list(ct.EV_BUSES), "EV buses (command channel order)")
        f_min_hz = d("f_min_hz", ct.F_MIN_HZ, "reject frames with a frequency below this, Hz")
        f_max_hz = d("f_max_hz", ct.F_MAX_HZ, "reject frames with a frequency above this, Hz")
        self.input_wait_s = d("input_wait_s", 0.05, "wall time a frame waits at most for the previous "
                                              "command, s (lock-step: above the plant's deadline)")
        diag_period_s = d("diag_period_s", 1.0, "wall time between /diagnostics messages, s")
        if not gain_file:
            raise ObserverError("parameter gain_file is required")
        g = load_gain_file(gain_file, expected_case_hash or None)
        if abs(g.frame_period_s - frame_period_s) > 1e-9:
            raise ObserverError(f"gain file is for frames of {g.frame_period_s} s, "
                                f"frame_period_s is {frame_period_s} s")
        n_u = 2 * len(ev_buses)
        if g.Br.shape[1] != n_u:
            raise ObserverError(f"gain file has {g.Br.shape[1]} inputs, ev_buses gives {n_u}")
        # the sampled observer exactly as the synthesis pipeline verified it
        mats = ObserverMatrices.from_discrete(g.Ad_obs, g.Bd_obs, g.Ld_obs, g.C_obs)
        self.core = StateObserver(mats, f_min_hz, f_max_hz)
        self.state_names = [f"x{i}" for i in range(mats.n_states)]
        self.answer = ru.FrameAnswer(ru.publisher(self, ct.STATE_ESTIMATE))
        self.pub_diag = ru.publisher(self, ct.DIAGNOSTICS)
        ru.subscription(self, ct.PMU, self.pmu_callback)
        self.cmd_auth = Authenticator(ct.EV_COMMAND.name)
        ru.subscription(self, ct.EV_COMMAND, self.command_callback)
        self._msg = ct.msg_class(ct.STATE_ESTIMATE)()
        self._pending: ct.PmuFrame | None = None
        self._last_pmu_seq: int | None = None    # seq of the latest PMU frame received
        self._resent_seq: int | None = None      # ... of the latest one received twice
        self._pending_since = 0.0
        self._last_stamp_ns = 0
        clock = ru.steady_clock()
        # one-shot wake-up for a frame waiting on its input: armed only while a frame waits
        self._wait_timer = self.create_timer(max(self.input_wait_s, 1e-3), self.poll_callback, clock=clock,
                                             autostart=False)
        self.create_timer(diag_period_s, self.diag_callback, clock=clock)
        self.get_logger().info(f"observer: {mats.n_states} states, controller {g.controller!r}, "
                               f"gain file {gain_file}")

    def pmu_callback(self, msg) -> None:
        ru.trace("obs_pmu_in", -1)
        try:
            frame = ct.unpack_pmu(msg, names=False)
        except ct.ContractError as exc:
            self.core.counters.rejected += 1
            self.get_logger().warning(f"PMU frame rejected: {exc}", throttle_duration_sec=1.0)
            return
        if frame.seq == self._last_pmu_seq:
            self._resent_seq = frame.seq
        self._last_pmu_seq = frame.seq
        if self.answer.resend(frame.seq):
            return
        if self._pending is not None:
            self._process(self._pending)
        waits_for = self.core.needs_input(frame.seq)
        if self.input_wait_s > 0 and waits_for is not None and waits_for != self._resent_seq:
            self._pending = frame
            self._pending_since = time.monotonic()
            self._wait_timer.reset()
            return
        self._process(frame)

    def command_callback(self, msg) -> None:
        ru.trace("obs_cmd_in", -1)
        if not self.cmd_auth.check(msg):
            self.get_logger().warning("EV command with a wrong authenticity tag refused",
                                      throttle_duration_sec=1.0)
            return
        try:
            cmd = ct.unpack_ev_command(msg, names=False)
        except ct.ContractError:
            self.core.counters.bad_inputs += 1
            return
        self.core.on_command(cmd.seq, cmd.values)
        if self._pending is not None and self.core.needs_input(self._pending.seq) is None:
            self._process(self._pending)

    def poll_callback(self) -> None:
        self._wait_timer.cancel()
        if self._pending is not None:
            self._process(self._pending)

    def _process(self, frame: ct.PmuFrame) -> None:
        if self._pending is not None:
            self._wait_timer.cancel()
        self._pending = None
        x = self.core.on_frame(frame.seq, frame.f_hz, frame.stat, frame.stamp_ns)
        if x is None:
            reason = self.core.last_reject
            if reason is not None:
                self.get_logger().warning(f"frame {frame.seq} rejected: {reason.value}",
                                          throttle_duration_sec=1.0)
            return
        self._last_stamp_ns = frame.stamp_ns
        ru.trace("obs_est_out", frame.seq)          # computed; packing and publishing follow
        self.answer.publish(frame.seq, ct.pack_state_estimate(frame.seq, frame.stamp_ns, x,
                                                              self.state_names, self._msg))

    def diag_callback(self) -> None:
        c = self.core.counters
        st = ct.pack_status(self.get_name(), "ok" if not c.rejected else "rejected frames",
                            dict(vars(c), forged_refused=self.cmd_auth.refused,
                                 **ru.node_counters(self)), level=1 if c.rejected or c.missing_inputs else 0)
        self.pub_diag.publish(ct.pack_diagnostics(self._last_stamp_ns, [st]))


def main(args=None) -> int:
    return ru.run(ObserverNode, "observer", args)


if __name__ == "__main__":
    raise SystemExit(main())
