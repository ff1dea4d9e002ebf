"""A vehicle's perception in Python: plays a scenario file into the live feed as EgoStatus and
ObjectList messages, one of each per step, and takes the SafeTrajectory of each frame back.

The pipeline runs in lock-step mode: ``launcher run --live --map MAP --live-trigger ego_status``.
The first ``[adapter].start_step`` steps only fill the adapter's histories and get no plan. The
script opens every service with the links' own settings, so it may start before the planner's
processes (it waits for them). Messages are the ctypes classes of ``contract.json``
(``emoe_ipc``). The ego's dynamics are the backward differences of the logged states over one
step, a simple stand-in for what a vehicle measures; the Rust replay publisher derives them
exactly as replay does, for bit-identical plans.

    python services/safety/python/live_publisher.py --config config/planner.toml --scenario FILE

It prints one line per plan (``frame <id> status <name> reasons <names>``) and a summary, and
exits non-zero when a plan does not come within ``[adapter].answer_timeout_ms``.
"""

from __future__ import annotations

import argparse
import ctypes
import math
import json
import sys
import time
import tomllib
from pathlib import Path

import iceoryx2 as iox2

sys.path.insert(0, str(Path(__file__).resolve().parent))
import emoe_ipc as ipc  # noqa: E402

WHEELBASE_M = 3.089  # the Pacifica's (kinematics::VehicleParams::pacifica)
TYPE_NAMES = {"vehicle": "VEHICLE", "pedestrian": "PEDESTRIAN", "cyclist": "CYCLIST", "static": "STATIC"}


class LiveFeed:
    """The two input publishers (with their notifiers) and the SafeTrajectory subscriber."""

    def __init__(self, config_path: Path, prefix: str | None, contract: ipc.Contract):
        cfg = tomllib.loads(config_path.read_text(encoding="utf-8"))
        self.c, self.ipc_cfg, services = contract, cfg["ipc"], cfg["services"]
        self.adapter = cfg.get("adapter", {})
        config = iox2.config.from_file(iox2.FilePath.new(str(config_path.parent / self.ipc_cfg["iceoryx2_config"])))
        config.global_cfg.prefix = iox2.FileName.new(prefix or self.ipc_cfg["prefix"])
        self.node = (
            iox2.NodeBuilder.new()
            .name(iox2.NodeName.new("python-live-publisher"))
            .config(config)
            .signal_handling_mode(iox2.SignalHandlingMode.HandleTerminationRequests)
            .create(iox2.ServiceType.Ipc)
        )
        self.ego_pub, self.ego_notifier, self.ego_service = self._publisher(
            services.get("ego_status", "emoe/ego_status"), contract.EgoStatus
        )
        self.obj_pub, self.obj_notifier, self.obj_service = self._publisher(
            services.get("object_list", "emoe/object_list"), contract.ObjectList
        )
        # to see when inference is up (it subscribes after its warm-up)
        self.candidates_service = self._pubsub(services["plan_candidates"], contract.PlanCandidates)
        name = services["safe_trajectory"]
        self.plans_service = self._pubsub(name, contract.SafeTrajectory)
        self.plans = self.plans_service.subscriber_builder().buffer_size(self.ipc_cfg.get("subscriber_buffer", 4)).create()
        self.listener = self._event(name).listener_builder().create()
        self.waitset = iox2.WaitSetBuilder.new().create(iox2.ServiceType.Ipc)
        self.guard = self.waitset.attach_notification(self.listener)

    def _pubsub(self, name: str, payload: type):
        return ipc.open_link(self.node, name, payload, self.ipc_cfg)

    def _event(self, name: str):
        return ipc.open_link_events(self.node, name, self.ipc_cfg)

    def _publisher(self, name: str, payload: type):
        service = self._pubsub(name, payload)
        pub = service.publisher_builder().max_loaned_samples(1).backpressure_strategy(iox2.BackpressureStrategy.RetryUntilDelivered).create()
        return pub, self._event(name).notifier_builder().create(), service

    def wait_for_pipeline(self, timeout_s: float) -> bool:
        """True once the adapter (live mode) subscribes to both inputs and the inference and
        safety stages publish; then the input publishers attach to the adapter's ports, so the
        first sends wait for a full buffer instead of being dropped."""
        until = time.monotonic() + timeout_s
        while time.monotonic() < until:
            if (
                self.ego_service.dynamic_config.number_of_subscribers >= 1
                and self.obj_service.dynamic_config.number_of_subscribers >= 1
                and self.candidates_service.dynamic_config.number_of_publishers >= 1
                and self.plans_service.dynamic_config.number_of_publishers >= 1
            ):
                self.ego_pub.update_connections()
                self.obj_pub.update_connections()
                return True
            time.sleep(0.02)
        return False

    def send(self, pub, service, notifier, payload: type, fill, timeout_s: float = 10.0) -> None:
        """Publishes one message and wakes the adapter. A publisher blocks on a full buffer only
        once the subscriber has received from it; before that (the adapter has not woken since
        this publisher appeared) a full buffer drops the sample and `send` reports 0 receivers.
        Such a message is sent again until every subscriber has it, so none is lost (an observer
        that did get it sees it twice)."""
        until = time.monotonic() + timeout_s
        while True:
            loan = pub.loan_uninit()
            msg = payload.from_address(loan.payload_ptr)
            ctypes.memset(ctypes.addressof(msg), 0, ctypes.sizeof(msg))
            fill(msg)
            delivered = loan.assume_init().send()
            notifier.notify()
            if delivered >= service.dynamic_config.number_of_subscribers:
                return
            if time.monotonic() > until:
                raise TimeoutError("a subscriber takes no input (is the adapter in live mode?)")
            time.sleep(0.002)

    def next_plan(self, timeout_s: float):
        """The next SafeTrajectory as a copy, or None after ``timeout_s``."""
        until = time.monotonic() + timeout_s
        while True:
            self.listener.try_wait()
            sample = self.plans.receive()
            if sample is not None:
                plan = self.c.SafeTrajectory()
                ctypes.memmove(ctypes.addressof(plan), ctypes.addressof(sample.payload().contents), ctypes.sizeof(plan))
                sample.delete()
                return plan
            left = until - time.monotonic()
            if left <= 0:
                return None
            _, result = self.waitset.wait_and_process_with_timeout(iox2.Duration.from_millis(max(1, min(100, int(left * 1000)))))
            if result in (iox2.WaitSetRunResult.TerminationRequest, iox2.WaitSetRunResult.Interrupt):
                return None

    def close(self) -> None:
        self.guard.delete()
        self.waitset.delete()
        for port in (self.plans, self.listener, self.ego_pub, self.ego_notifier, self.obj_pub, self.obj_notifier):
            port.delete()


def finite(*v) -> bool:
    return all(x is not None and math.isfinite(x) for x in v)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default="config/planner.toml", type=Path)
    ap.add_argument("--prefix", help="iceoryx2 prefix, overriding [ipc].prefix")
    ap.add_argument("--scenario", required=True, type=Path, help="scenario JSON v1 to play")
    ap.add_argument("--max-steps", type=int, default=0, help="play at most this many steps (0: all)")
    ap.add_argument("--contract", type=Path, default=ipc.DEFAULT_CONTRACT)
    args = ap.parse_args(argv)
    c = ipc.Contract(args.contract)
    sc = json.loads(args.scenario.read_text(encoding="utf-8"))
    dt, ego_i, agents = sc["dt"], sc["ego_index"], sc["agents"]
    ego = agents[ego_i]
    steps = [t for t in range(sc["num_steps"]) if ego["valid"][t] and finite(ego["x"][t], ego["y"][t], ego["heading"][t])]
    if args.max_steps:
        steps = steps[: args.max_steps]
    feed = LiveFeed(args.config, args.prefix, c)
    warmup = int(feed.adapter.get("start_step", 19))
    answer_timeout_s = feed.adapter.get("answer_timeout_ms", 10000) / 1000.0
    if not feed.wait_for_pipeline(feed.adapter.get("startup_timeout_ms", 60000) / 1000.0):
        print("live-publisher: the live pipeline did not come up (is `launcher run --live` running with this prefix?)", file=sys.stderr)
        return 1
    cap = c.caps["OBJECT_LIST_CAP"]
    contract_hash = c.contract_hash
    plans = fallbacks = 0
    prev = None
    for seq, t in enumerate(steps, start=1):
        time_us = round(t * dt * 1e6)

        def fill_objects(m, t=t, seq=seq, time_us=time_us):
            m.contract_hash, m.sequence, m.timestamp_us = contract_hash, seq, time_us
            n = 0
            for i, a in enumerate(agents):
                if i == ego_i or not a["valid"][t] or not finite(a["x"][t], a["y"][t], a["heading"][t], a["vx"][t], a["vy"][t]):
                    continue
                if n == cap:
                    m.over_capacity = 1
                    break
                o = m.objects[n]
                o.track_id = i + 1
                o.x_m, o.y_m, o.heading_rad, o.vx_mps, o.vy_mps = a["x"][t], a["y"][t], a["heading"][t], a["vx"][t], a["vy"][t]
                o.length_m, o.width_m = a["length"], a["width"]
                o.object_type = c.raw["object_types"][TYPE_NAMES.get(a["type"], "OTHER")]
                o.size_is_default = 1 if a.get("size_is_default") else 0
                n += 1
            m.count = n

        x, y, h, vx, vy = ego["x"][t], ego["y"][t], ego["heading"][t], ego["vx"][t] or 0.0, ego["vy"][t] or 0.0
        ax = ay = yaw_rate = steering = 0.0
        if prev is not None:
            span = (t - prev[0]) * dt
            dvx, dvy = (vx - prev[4]) / span, (vy - prev[5]) / span
            ax, ay = math.cos(h) * dvx + math.sin(h) * dvy, -math.sin(h) * dvx + math.cos(h) * dvy
            yaw_rate = math.atan2(math.sin(h - prev[3]), math.cos(h - prev[3])) / span
            v = math.cos(h) * vx + math.sin(h) * vy
            steering = math.atan(WHEELBASE_M * yaw_rate / v) if abs(v) > 0.5 else 0.0
        prev = (t, x, y, h, vx, vy)

        def fill_ego(m, seq=seq, time_us=time_us):
            m.contract_hash, m.sequence, m.timestamp_us = contract_hash, seq, time_us
            m.x_m, m.y_m, m.heading_rad, m.vx_mps, m.vy_mps = x, y, h, vx, vy
            m.ax_mps2, m.ay_mps2, m.yaw_rate_radps, m.steering_rad = ax, ay, yaw_rate, steering
            m.length_m, m.width_m = ego["length"], ego["width"]

        feed.send(feed.obj_pub, feed.obj_service, feed.obj_notifier, c.ObjectList, fill_objects)
        feed.send(feed.ego_pub, feed.ego_service, feed.ego_notifier, c.EgoStatus, fill_ego)
        if seq <= warmup:
            continue
        plan = feed.next_plan(answer_timeout_s)
        if plan is None:
            print(f"live-publisher: no plan for step {t} within {answer_timeout_s} s", file=sys.stderr)
            feed.close()
            return 1
        plans += 1
        fallbacks += plan.status != c.status("candidate")
        print(f"frame {plan.header.frame_id} status {c.status_name(plan.status)} reasons {','.join(c.reason_names(plan.reasons)) or '-'}", flush=True)
    feed.close()
    print(f"live-publisher: {len(steps)} steps sent, {plans} plans back ({fallbacks} fallbacks)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
