"""cms_ocpp_bridge node: defender command in, OCPP 2.1 requests built, applied set-points out.

Thin shell over :mod:`cms_ocpp_bridge.core`.  The applied set-points answer
the command's frame (frame_id ``seq:frame_stamp_ns``) and carry per-channel
effect times (frame stamp + communication delay) and validities.  The node
also follows the PMU frames, so it can answer frames whose command is
missing (:class:`cms_ocpp_bridge.core.SetpointKeeper`).
"""

from __future__ import annotations

import os

# One BLAS thread: the per-frame matrices are small, and on a 2-core machine extra BLAS threads
# compete with the other nodes of the lock-step chain (measured: ANDES step 4.2 -> 3.2 ms/frame).
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import json
import threading
import time

import numpy as np
from evshield_base import contract as ct
from rclpy.node import Node

from evshield_base import rosnode as ru
from evshield_base.auth import Authenticator
from .core import CmsBridge, CmsConfig, CmsError, ClusterQuantizer, SetpointKeeper, default_clusters
from .csms import HOST, Csms, LinkConfig
from .link import LinkSession, station_ids


class CmsBridgeNode(Node):

    def __init__(self):
        super().__init__(ct.NODE_NAMES["cms_ocpp_bridge"], **ru.NODE_OPTIONS)
        d = lambda *a: ru.declare(self, *a)  # noqa: E731
        ev_buses = d("ev_buses", list(ct.EV_BUSES), "EV buses (channel order)")
        clusters = d("clusters_per_bus", [4], "EVCS clusters per bus: one value for all, or one per bus")
        capacity_mw = d("ev_capacity_mw", [], "EV capacity per bus, MW ([] = ev_fleet_mw by load)")
        capacity_mvar = d("ev_capacity_mvar", [], "reactive capacity per bus, Mvar ([] = same as MW)")
        fleet_mw = d("ev_fleet_mw", ct.EV_FLEET_MW, "total EV fleet for the default capacity, MW")
        delay_mode = d("delay_mode", "fixed", "'fixed' or 'gaussian'")
        delay_s = d("delay_s", 0.0, "fixed communication delay, s")
        delay_mean_s = d("delay_mean_s", 0.005, "Gaussian delay mean, s")
        delay_std_s = d("delay_std_s", 0.0025, "Gaussian delay standard deviation, s")
        delay_max_s = d("delay_max_s", 0.01, "Gaussian delay truncated to [0, delay_max_s], s")
        delay_per = d("delay_per", "bus", "'bus' (P and Q together) or 'channel'")
        uncertainty = d("uncertainty", 0.0, "multiplicative uncertainty half-width (0.05 = +/-5 %)")
        per_frame = d("uncertainty_per_frame", True, "redraw the uncertainty every frame (else once)")
        cap_mw = d("resource_cap_mw", 0.0, "total |P| available to the defender, MW (0 = no cap)")
        baseline = d("baseline_p_mw", [], "set-point baseline per bus, MW ([] = 0)")
        cluster_evs = d("cluster_evs", 0, "quantize to whole clusters of this many EVs (0 = off)")
        ev_rate_kw = d("ev_rate_kw", 24.0, "charging / V2G rate per EV, kW (cluster unit)")
        seed = d("seed", 0, "random seed for delays and uncertainty")
        ocpp_mode = d("ocpp_mode", "template", "'template', 'dataclass' or 'off'")
        validate_every = d("validate_every", 0, "schema-validate every n-th batch (0 = templates only)")
        diag_period_s = d("diag_period_s", 1.0, "wall time between /diagnostics messages, s")
        validity_s = d("validity_s", 0.5, "an applied set-point is valid this long after it takes "
                                          "effect, s; then the EVs ramp it to zero")
        expiry_ramp_s = d("expiry_ramp_s", 0.5, "ramp to zero after the validity, s")
        stale_frames = d("stale_frames", 3, "commands missing for more frames than this: answer "
                                            "each PMU frame at once with the held set-points")
        transport = d("transport", "none", "'none' (set-points modelled here) or 'websocket' "
                                           "(an OCPP 2.1 CSMS on 127.0.0.1, stations from evcs_sim)")
        per_bus = d("stations_per_bus", 1, "websocket: charging stations (clusters) per EV bus")
        profile = d("security_profile", 2, "websocket: OCPP security profile 1, 2 or 3")
        pki_dir = d("pki_dir", "", "websocket, profiles 2 and 3: the run's PKI folder")
        port = d("port", 0, "websocket: TCP port on 127.0.0.1 (0 = any free port)")
        answer_timeout_s = d("answer_timeout_s", 0.25, "websocket: a round waits this long for "
                                                       "its stations' reports, wall s")
        stations_timeout_s = d("stations_timeout_s", 30.0, "websocket: wait this long for every "
                                                           "station to boot before subscribing, s")
        reject_hold = d("reject_hold_frames", 50, "websocket: frames a station that answered "
                                                  "Rejected gets no share")
        self.link_stats_file = d("link_stats_file", "", "websocket: write the link statistics "
                                                        "(JSON) here at exit")
        self.resend_gap_s = d("resend_gap_s", 0.05, "a PMU frame coming again at least this much "
                              "wall time later is the plant's resend (its command was lost); "
                              "sooner, it is a duplicate, s")
        if transport not in ("none", "websocket"):
            raise CmsError(f"transport must be 'none' or 'websocket', got {transport!r}")
        if transport == "websocket":
            if not (int(per_bus) == per_bus and 1 <= per_bus <= 100):
                raise CmsError(f"stations_per_bus must be an integer in 1-100, got {per_bus}")
            clusters = [int(per_bus)]
        n_ev = len(ev_buses)
        cap_p = np.asarray(capacity_mw, float) if capacity_mw else ct.default_ev_capacity_mw(ev_buses, fleet_mw)
        cap_q = np.asarray(capacity_mvar, float) if capacity_mvar else cap_p.copy()
        if transport == "websocket":         # measured on the link / applied by the stations
            delay_mode, delay_s, uncertainty = "fixed", 0.0, 0.0
            link_validate, ocpp_mode, validate_every = validate_every, "off", 0   # the CSMS builds
        config = CmsConfig(
            capacity_p_mw=cap_p, capacity_q_mvar=cap_q, clusters_per_bus=default_clusters(n_ev, clusters),
            delay_mode=delay_mode, delay_s=delay_s, delay_mean_s=delay_mean_s, delay_std_s=delay_std_s,
            delay_max_s=delay_max_s, delay_per=delay_per, uncertainty=uncertainty,
            uncertainty_per_frame=per_frame, resource_cap_mw=cap_mw,
            baseline_p_mw=np.asarray(baseline, float) if baseline else None, seed=seed,
            ocpp_mode=ocpp_mode, validate_every=validate_every, validity_s=validity_s,
            expiry_ramp_s=expiry_ramp_s, stale_frames=stale_frames)
        websocket = transport == "websocket"
        self.core = CmsBridge(config, ClusterQuantizer(cluster_evs, ev_rate_kw)
                              if cluster_evs and not websocket else None)
        self.names = list(ct.ev_channel_names(ev_buses))
        self.keeper = SetpointKeeper(self.core)
        self.answer = ru.FrameAnswer(ru.publisher(self, ct.EV_APPLIED),
                                     Authenticator(ct.EV_APPLIED.name))
        self.pub_diag = ru.publisher(self, ct.DIAGNOSTICS)
        self.cmd_auth = Authenticator(ct.EV_COMMAND.name)
        self._last_pmu_seq = -1
        self._last_pmu_wall = 0.0
        self._msg = ct.msg_class(ct.EV_APPLIED)()
        self._stamp_ns = 0
        self._lock = threading.Lock()       # the keeper is shared with the CSMS thread
        self.session = self.csms = None
        if websocket:
            self._start_link(ev_buses, per_bus, profile, pki_dir, port, answer_timeout_s,
                             stations_timeout_s, validity_s, expiry_ramp_s, reject_hold, link_validate)
        ru.subscription(self, ct.EV_COMMAND, self.command_callback)
        ru.subscription(self, ct.PMU, self.pmu_callback)
        self.create_timer(diag_period_s, self.diag_callback, clock=ru.steady_clock())
        self.get_logger().info(f"CMS: {self.core.n_clusters} clusters, delay {delay_mode}, "
                               f"uncertainty {uncertainty:g}, OCPP {ocpp_mode}, transport {transport}")

    def _start_link(self, ev_buses, per_bus, profile, pki_dir, port, answer_timeout_s,
                    stations_timeout_s, validity_s, expiry_ramp_s, reject_hold, validate_every) -> None:
        """The CSMS: listen, wait for the stations to boot (the graph is not ready before)."""
        self.session = LinkSession(self.core, validity_s=validity_s, expiry_ramp_s=expiry_ramp_s,
                                   reject_hold_frames=reject_hold)
        ids = station_ids(ev_buses, per_bus)
        self.csms = Csms(LinkConfig(tuple(ids), security_profile=profile, pki_dir=pki_dir or None,
                                    port=port, answer_timeout_s=answer_timeout_s,
                                    validate_every=validate_every),
                         self.round_callback)
        port = self.csms.start()
        self.get_logger().info(f"CSMS listening on {HOST}:{port} (OCPP 2.1, security profile "
                               f"{profile}); waiting for {len(ids)} stations")
        missing = self.csms.wait_booted(stations_timeout_s)
        if missing:
            self.get_logger().warning(f"{len(missing)} of {len(ids)} stations did not boot within "
                                      f"{stations_timeout_s:g} s: {', '.join(missing[:8])}"
                                      f"{' ...' if len(missing) > 8 else ''}; going on without them")
        else:
            self.get_logger().info(f"all {len(ids)} stations booted")

    def command_callback(self, msg) -> None:
        ru.trace("cms_cmd_in", -1)
        if not self.cmd_auth.check(msg):
            self.get_logger().warning("EV command with a wrong authenticity tag refused",
                                      throttle_duration_sec=1.0)
            return
        try:
            cmd = ct.unpack_ev_command(msg, names=False)
            with self._lock:
                if self.answer.resend(cmd.seq):
                    return
                if self.session is not None:
                    if self.keeper.take_command(cmd.seq):
                        self.csms.submit(cmd.seq, cmd.stamp_ns, *self.session.payloads(
                            cmd.seq, cmd.stamp_ns, cmd.values, self.csms.connected_mask()))
                    return                          # answered by round_callback
                res = self.keeper.on_command(cmd.seq, cmd.stamp_ns, cmd.values, send=False)
                self._send(cmd.seq, cmd.stamp_ns, res)
                if res is not None:                 # after the applied set-points went out
                    self.core.send_requests(res)
        except (ct.ContractError, CmsError) as exc:
            self.get_logger().warning(f"command rejected: {exc}", throttle_duration_sec=1.0)

    def round_callback(self, rnd) -> None:
        """(CSMS thread) the stations' reports of a frame: what the EVs apply, published."""
        with self._lock:
            self._send(rnd.seq, rnd.stamp_ns, self.keeper.commit(rnd.stamp_ns, self.session.result(rnd)))

    def pmu_callback(self, msg) -> None:
        try:
            frame = ct.unpack_pmu(msg, names=False)
        except ct.ContractError:
            return                                  # the defender counts unreadable frames
        now = time.monotonic()
        again = frame.seq == self._last_pmu_seq and now - self._last_pmu_wall >= self.resend_gap_s
        if frame.seq > self._last_pmu_seq:
            self._last_pmu_seq, self._last_pmu_wall = frame.seq, now
        elif not again:
            return                                  # a duplicate or an older frame
        with self._lock:
            if again and self.answer.resend(frame.seq):
                return
            res = self.keeper.on_frame(frame.seq, frame.stamp_ns, again)
            if res is not None:
                self.get_logger().warning(f"frame {frame.seq}: no command, held set-points sent "
                                          f"(total {self.core.counters.stale_answers})",
                                          throttle_duration_sec=1.0)
            self._send(frame.seq, frame.stamp_ns, res)

    def _send(self, seq: int, stamp_ns: int, res) -> None:
        if res is None:
            return
        self._stamp_ns = stamp_ns
        ru.trace("cms_applied_out", seq)            # computed; packing and publishing follow
        self.answer.publish(seq, ct.pack_plant_input(seq, stamp_ns, res.applied, res.delay_s,
                                                     self.names, self._msg, res.validity_s))

    def diag_callback(self) -> None:
        c = self.core.counters
        link = {}
        if self.session is not None:
            link = dict({f"link_{k}": v for k, v in vars(self.session.link.counters).items()},
                        **{f"csms_{k}": v for k, v in self.csms.counters.items()},
                        stations_connected=int(self.csms.connected_mask().sum()))
        st = ct.pack_status(self.get_name(), "ok", dict(vars(c), **link, clusters=self.core.n_clusters,
                                                   forged_refused=self.cmd_auth.refused,
                                                   **self.keeper.commands.counters("command_"),
                                                   **ru.node_counters(self)),
                            level=1 if c.rejected else 0)
        self.pub_diag.publish(ct.pack_diagnostics(self._stamp_ns, [st]))


    def destroy_node(self):
        if self.csms is not None:
            self.csms.stop()
            if self.link_stats_file:
                stats = self.csms.stats()
                stats["link_counters"] = vars(self.session.link.counters)
                stats["rejected_by_station"] = dict(zip(self.csms.config.station_ids,
                                                        self.session.link.rejected_by_station.tolist()))
                tmp = self.link_stats_file + ".tmp"
                with open(tmp, "w") as f:
                    json.dump(stats, f, indent=1)
                os.replace(tmp, self.link_stats_file)
        super().destroy_node()


def main(args=None) -> int:
    return ru.run(CmsBridgeNode, "cms_ocpp_bridge", args)


if __name__ == "__main__":
    raise SystemExit(main())
