"""attacker node: answers every PMU frame with the attack load per bus.

Thin shell over :mod:`attacker_node.core`.  One answer per frame (also when
the load is zero) so the grid's lock-step waits for it; the feedback attacks
('dynamic': frequency feedback, paper attacks 3 and 4; 'dynamic_estimator':
modal-estimator feedback, beyond the paper) use the frame's frequencies.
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
from evshield_base.faults import SeqGate
from .core import PARAMS, strategy_from_params


class AttackerNode(Node):

    def __init__(self):
        super().__init__(ct.NODE_NAMES["attacker_node"], **ru.NODE_OPTIONS)
        d = lambda *a: ru.declare(self, *a)  # noqa: E731
        strategy = d("strategy", PARAMS["strategy"], "'none', 'static', 'switching', 'dynamic' (frequency "
                                           "feedback) or 'dynamic_estimator'")
        buses = d("attack_buses", PARAMS["attack_buses"], "attacked buses (channel order)")
        total_mw = d("total_mw", PARAMS["total_mw"], "attack size (static step / switching on-level / dynamic "
                                        "saturation), MW, split over the buses")
        start_s = d("start_s", PARAMS["start_s"], "attack start, s")
        stop_s = d("stop_s", PARAMS["stop_s"], "attack end, s (< 0: never)")
        weights = d("weights", PARAMS["weights"], "split weights per bus ([] = equal)")
        frame_period_s = d("frame_period_s", PARAMS["frame_period_s"], "PMU frame period, s")
        freq_hz = d("freq_hz", PARAMS["freq_hz"], "switching: frequency, Hz (0: find it by reconnaissance)")
        recon_start_s = d("recon_start_s", PARAMS["recon_start_s"], "switching: reconnaissance start, s")
        recon_s = d("recon_s", PARAMS["recon_s"], "switching: reconnaissance (chirp) duration, s")
        chirp_mw = d("chirp_mw", PARAMS["chirp_mw"], "switching: chirp amplitude, MW total")
        chirp_f0_hz = d("chirp_f0_hz", PARAMS["chirp_f0_hz"], "switching: chirp start frequency, Hz")
        chirp_f1_hz = d("chirp_f1_hz", PARAMS["chirp_f1_hz"], "switching: chirp end frequency, Hz")
        model_path = d("linear_model_path", PARAMS["linear_model_path"], "dynamic: the attacker's LinearModel .npz "
                                                "('' = the project's 39-bus linearization)")
        lambda_att = d("lambda_att", PARAMS["lambda_att"], "dynamic*: target region Re(s) > lambda_att, 1/s")
        sensors = d("sensors", PARAMS["sensors"], "dynamic: generator frequencies fed back (output names, "
                                        "e.g. 'G30' or 'df_G30_Hz'; ['all'] = every generator)")
        modes = d("target_modes", PARAMS["target_modes"], "dynamic: targeted swing modes ('inter-area', "
                                                "'all' or a count as a string)")
        n_modes = d("n_modes", PARAMS["n_modes"], "dynamic_estimator: number of targeted modes")
        kick_s = d("kick_s", PARAMS["kick_s"], "dynamic*: duration of the opening kick, s")
        kick_fraction = d("kick_fraction", PARAMS["kick_fraction"], "dynamic*: opening kick, fraction of the budget")
        diag_period_s = d("diag_period_s", 1.0, "wall time between /diagnostics messages, s")
        self.drop_answer_seq = d("drop_answer_seq", -1, "test hook: the first answer to this frame "
                                                        "is lost (-1 off)")
        self.core = strategy_from_params(dict(
            strategy=strategy, attack_buses=buses, total_mw=total_mw, start_s=start_s,
            stop_s=stop_s, weights=weights, frame_period_s=frame_period_s, freq_hz=freq_hz,
            recon_start_s=recon_start_s, recon_s=recon_s, chirp_mw=chirp_mw,
            chirp_f0_hz=chirp_f0_hz, chirp_f1_hz=chirp_f1_hz, linear_model_path=model_path,
            lambda_att=lambda_att, sensors=sensors, target_modes=modes, n_modes=n_modes,
            kick_s=kick_s, kick_fraction=kick_fraction))
        if strategy == "dynamic":
            des = self.core.design
            self.get_logger().info(
                "frequency-feedback attack design: targeted eigenvalues " + ", ".join(
                    f"{e0.real:.3f}{e0.imag:+.3f}j -> {e.real:.3f}{e.imag:+.3f}j"
                    for e0, e in zip(des.open_loop_modes, des.targeted))
                + f"; |K| {np.linalg.norm(des.K):.0f} MW/Hz (Frobenius), "
                  f"{np.linalg.norm(des.K, 2):.0f} MW/Hz (2-norm)")
        elif strategy == "dynamic_estimator":
            from .dynamic import estimator_attack_bound

            eig = self.core.design.closed_loop_eigenvalues
            self.get_logger().info("estimator attack design: targeted eigenvalues " + ", ".join(
                f"{e.real:.3f}{e.imag:+.3f}j" for e in eig if e.imag > 0)
                + f"; its own loop's abscissa {estimator_attack_bound(self.core.design):.3f} 1/s")
        self.period_ns = ct.s_to_ns(frame_period_s)
        self.names = list(ct.attack_channel_names(buses))
        self.answer = ru.FrameAnswer(ru.publisher(self, ct.ATTACK), Authenticator(ct.ATTACK.name))
        self.frames = SeqGate()
        self.pub_diag = ru.publisher(self, ct.DIAGNOSTICS)
        ru.subscription(self, ct.PMU, self.pmu_callback)
        self._msg = ct.msg_class(ct.ATTACK)()
        self._stamp_ns = 0
        self.unreadable_frames = self.answers = 0
        self.create_timer(diag_period_s, self.diag_callback, clock=ru.steady_clock())
        self.get_logger().info(f"attack {strategy} on buses {buses}")

        self._reported = False

    def pmu_callback(self, msg) -> None:
        ru.trace("att_pmu_in", -1)
        try:
            frame = ct.unpack_pmu(msg, names=False)
        except ct.ContractError as exc:
            self.unreadable_frames += 1
            self.get_logger().warning(f"PMU frame unreadable: {exc}", throttle_duration_sec=1.0)
            return
        if self.answer.resend(frame.seq):
            return
        if not self.frames.take(frame.seq):         # a repeat or older frame: never used twice
            return
        ans = self.core.answer(frame.seq, frame.stamp_ns, self.period_ns, frame.f_hz)
        ru.trace("att_out", frame.seq)              # computed; packing and publishing follow
        if not self._reported and getattr(self.core, "response", None) is not None:
            self._reported = True
            self.get_logger().info(f"reconnaissance: switching at {self.core.freq_hz:.3f} Hz")
        msg = ct.pack_plant_input(frame.seq, frame.stamp_ns, ans.p_mw, ans.delay_s, self.names,
                                  self._msg)
        if frame.seq == self.drop_answer_seq:
            self.answer.keep(frame.seq, msg)        # lost on the way; sent when the frame comes again
        else:
            self.answer.publish(frame.seq, msg)
        self.answers += 1
        self._stamp_ns = frame.stamp_ns

    def diag_callback(self) -> None:
        counters = dict(answers=self.answers, unreadable_frames=self.unreadable_frames,
                        **self.frames.counters("frame_"), **ru.node_counters(self))
        st = ct.pack_status(self.get_name(), "ok", counters, level=1 if self.unreadable_frames else 0)
        self.pub_diag.publish(ct.pack_diagnostics(self._stamp_ns, [st]))


def main(args=None) -> int:
    return ru.run(AttackerNode, "attacker", args)


if __name__ == "__main__":
    raise SystemExit(main())
