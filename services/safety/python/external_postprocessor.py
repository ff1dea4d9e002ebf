"""An external post-processor: a Python process that takes the safety stage's place.

Any process that subscribes to ``PlanCandidates`` and ``PerceptionFrame`` and publishes exactly one
``SafeTrajectory`` per frame replaces the default ``safety`` stage; nothing else in the chain
changes. This one is the example to start from (see ``README.md`` beside it). Its policy is
deliberately small and complete:

- every PerceptionFrame is remembered (its header and the ego's current state, copied out of
  shared memory: a few hundred bytes) until it is answered, in frame order;
- when the frame's PlanCandidates arrive, the most probable candidate whose values are finite
  and whose speeds and steps are physically plausible is published in the map frame;
- when no candidate passes, or the frame's deadline passes without candidates, a comfortable
  stop along the ego's heading is published, with the reason bits set;
- one JSON line per answer goes to ``--run-file`` in the format of the Rust stage, so
  ``launcher report`` reads it.

Messages are the contract's ctypes structures (``emoe_ipc.py``, generated from
``models/emoe/contract.json``); payloads are read and written in place in shared memory.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import math
import sys
import time
import tomllib
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import iceoryx2 as iox2

sys.path.insert(0, str(Path(__file__).resolve().parent))
import emoe_ipc as ipc  # noqa: E402

MAX_SPEED_MPS = 40.0
MAX_STEP_M = MAX_SPEED_MPS * 0.1 * 1.5
STOP_DECEL_MPS2 = 3.0  # inside nuPlan's comfort bound (4.05 m/s^2)


def now_ns() -> int:
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


@dataclass
class Pending:
    header: bytes  # the PerceptionFrame header, copied
    frame_id: int
    deadline_ns: int
    ego: tuple[float, float, float, float]  # x, y, heading, speed (map frame)
    received_ns: int


class PostProcessor:
    def __init__(self, config_path: Path, prefix: str | None, run_file: Path | None, contract: ipc.Contract):
        self.c = contract
        cfg = tomllib.loads(config_path.read_text(encoding="utf-8"))
        base = config_path.parent
        try:
            ipc_cfg, services = cfg["ipc"], cfg["services"]
        except KeyError as e:
            raise SystemExit(f"{config_path}: missing section [{e.args[0]}]") from e
        iox_config_file = base / ipc_cfg.get("iceoryx2_config", "iceoryx2.toml")
        config = iox2.config.from_file(iox2.FilePath.new(str(iox_config_file))) if iox_config_file.is_file() else iox2.config.default()
        config.global_cfg.prefix = iox2.FileName.new(prefix or ipc_cfg["prefix"])
        iox2.set_log_level_from_env_or(iox2.LogLevel.Warn)
        self.node = (
            iox2.NodeBuilder.new()
            .name(iox2.NodeName.new("external-postprocessor"))
            .config(config)
            .signal_handling_mode(iox2.SignalHandlingMode.HandleTerminationRequests)
            .create(iox2.ServiceType.Ipc)
        )
        self.frame_type = contract.PerceptionFrame
        self.cand_sub, self.cand_listener = self._subscriber(services["plan_candidates"], contract.PlanCandidates, ipc_cfg)
        self.frame_sub, self.frame_listener = self._subscriber(services["perception_frame"], contract.PerceptionFrame, ipc_cfg)
        self.pub, self.notifier = self._publisher(services["safe_trajectory"], contract.SafeTrajectory, ipc_cfg)
        self.pending: OrderedDict[int, Pending] = OrderedDict()
        self.run = run_file.open("a", encoding="utf-8") if run_file else None
        self.t_f = contract.caps["T_F"]
        self.answered = 0
        self.rejected = 0

    def _pubsub(self, name: str, payload: type, c: dict):
        # the PerceptionFrame link keeps a history for a restarted stage (ipc.frame_history,
        # ipc_link's IpcSettings); every opener must ask for the same
        history = min(c.get("frame_history", 3), c.get("subscriber_buffer", 4)) if payload is self.frame_type else 0
        return ipc.open_link(self.node, name, payload, c, history)

    def _event(self, name: str, c: dict):
        return ipc.open_link_events(self.node, name, c)

    def _subscriber(self, name: str, payload: type, c: dict):
        sub = self._pubsub(name, payload, c).subscriber_builder().buffer_size(c.get("subscriber_buffer", 4)).create()
        listener = self._event(name, c).listener_builder().create()
        return sub, listener

    def _publisher(self, name: str, payload: type, c: dict):
        pub = self._pubsub(name, payload, c).publisher_builder().max_loaned_samples(1).backpressure_strategy(iox2.BackpressureStrategy.RetryUntilDelivered).create()
        notifier = self._event(name, c).notifier_builder().create()
        return pub, notifier

    # --- receiving -------------------------------------------------------------------------

    def take_frames(self) -> None:
        while (sample := self.frame_sub.receive()) is not None:
            f = sample.payload().contents
            t = now_ns()
            hist_valid = f.ego.history_valid[self.c.caps["T_H"] - 1]
            cur = f.ego.history[self.c.caps["T_H"] - 1]
            ego = (cur.x, cur.y, cur.heading, math.hypot(cur.vx, cur.vy))
            if f.header.contract_hash != self.c.contract_hash or hist_valid != 1 or not all(map(math.isfinite, ego)):
                self.rejected += 1
                ego = (0.0, 0.0, 0.0, 0.0) if not all(map(math.isfinite, ego)) else ego
            self.pending[f.header.frame_id] = Pending(bytes(f.header), f.header.frame_id, f.header.deadline_ns, ego, t)
            sample.delete()

    def take_candidates(self) -> None:
        while (sample := self.cand_sub.receive()) is not None:
            p = sample.payload().contents
            fid = p.header.frame_id
            # answer older frames that can no longer get candidates (the chain is in order)
            for old in [k for k in self.pending if k < fid]:
                self.answer(self.pending.pop(old), None, self.c.reason("no_candidates"))
            pend = self.pending.pop(fid, None)
            if pend is not None:
                self.answer(pend, p, 0)
            else:
                self.rejected += 1  # candidates for a frame we never saw (or answered already)
            sample.delete()

    def expire(self) -> None:
        t = now_ns()
        for fid in [k for k, v in self.pending.items() if v.deadline_ns and v.deadline_ns <= t]:
            self.answer(self.pending.pop(fid), None, self.c.reason("deadline_missed"))

    # --- choosing --------------------------------------------------------------------------

    def plausible(self, traj) -> bool:
        px = py = 0.0
        for t in range(self.t_f):
            x, y, h, v = traj[t][0], traj[t][1], traj[t][2], traj[t][3]
            if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(h) and math.isfinite(v)):
                return False
            if v < -0.5 or v > MAX_SPEED_MPS or math.hypot(x - px, y - py) > MAX_STEP_M:
                return False
            px, py = x, y
        return True

    def answer(self, pend: Pending, cand, reasons: int) -> None:
        loan = self.pub.loan_uninit()
        out = self.c.SafeTrajectory.from_address(loan.payload_ptr)
        ctypes.memset(ctypes.addressof(out), 0, ctypes.sizeof(out))
        ctypes.memmove(ctypes.addressof(out.header), pend.header, len(pend.header))
        chosen, prob = -1, 0.0
        if cand is not None:
            ctypes.memmove(ctypes.addressof(out.header), ctypes.addressof(cand.header), ctypes.sizeof(cand.header))
            order = sorted(range(cand.candidate_count), key=lambda k: -cand.probabilities[k])
            for k in order:
                if self.plausible(cand.trajectories[k]):
                    chosen, prob = k, float(cand.probabilities[k])
                    break
            if chosen < 0:
                reasons |= (
                    self.c.reason("non_finite") | self.c.reason("kinematic_limit")
                    if cand.candidate_count
                    else self.c.reason("no_candidates")
                )
        if chosen >= 0:
            ex, ey, eh = cand.map_from_ego[0], cand.map_from_ego[1], cand.map_from_ego[2]
            c, s = math.cos(eh), math.sin(eh)
            traj = cand.trajectories[chosen]
            for t in range(self.t_f):
                x, y, h, v = traj[t][0], traj[t][1], traj[t][2], traj[t][3]
                out.points[t][0] = ex + c * x - s * y
                out.points[t][1] = ey + s * x + c * y
                out.points[t][2] = math.atan2(math.sin(eh + h), math.cos(eh + h))
                out.points[t][3] = v
            out.status, out.candidate_index, out.probability = self.c.status("candidate"), chosen, prob
        else:
            x, y, h, v = pend.ego
            for t in range(self.t_f):
                v = max(0.0, v - STOP_DECEL_MPS2 * 0.1)
                x += v * 0.1 * math.cos(h)
                y += v * 0.1 * math.sin(h)
                out.points[t][0], out.points[t][1], out.points[t][2], out.points[t][3] = x, y, h, v
            out.status, out.candidate_index, out.probability = self.c.status("stop"), -1, 0.0
            out.header.flags |= self.c.flag("FALLBACK")
        out.reasons = reasons
        out.header.stamps[self.c.stage("safety")].received_ns = pend.received_ns
        out.header.stamps[self.c.stage("safety")].published_ns = now_ns()
        record = self.record(out)
        loan.assume_init().send()
        self.notifier.notify()
        self.answered += 1
        if self.run:
            self.run.write(json.dumps(record) + "\n")
            self.run.flush()

    def record(self, out) -> dict:
        h = out.header
        return {
            "frame_id": h.frame_id,
            "scenario_time_us": h.scenario_time_us,
            "deadline_ns": h.deadline_ns,
            "stamps_ns": [[h.stamps[i].received_ns, h.stamps[i].published_ns] for i in range(4)],
            "status": self.c.status_name(out.status),
            "reasons": self.c.reason_names(out.reasons),
            "candidate_index": out.candidate_index,
            "probability": out.probability,
            "routed_scene": None,
            "ort_us": None,
            "end_x_m": out.points[self.t_f - 1][0],
            "end_y_m": out.points[self.t_f - 1][1],
            "model_version": bytes(h.model_version).split(b"\0", 1)[0].decode("utf-8", "replace"),
            "flags": h.flags,
        }

    def close(self) -> None:
        """Releases every port before the node goes, so nothing stays behind in /dev/shm."""
        for port in (self.cand_sub, self.cand_listener, self.frame_sub, self.frame_listener, self.pub, self.notifier):
            port.delete()
        if self.run:
            self.run.close()
        del self.node

    # --- the loop --------------------------------------------------------------------------

    def run_forever(self) -> None:
        waitset = iox2.WaitSetBuilder.new().create(iox2.ServiceType.Ipc)
        guards = [waitset.attach_notification(self.frame_listener), waitset.attach_notification(self.cand_listener)]
        while True:
            # sleep until data arrives or the earliest pending deadline passes
            timeout_ns = 1_000_000_000
            if self.pending:
                timeout_ns = max(0, min(p.deadline_ns for p in self.pending.values()) - now_ns())
            _, result = waitset.wait_and_process_with_timeout(iox2.Duration.from_nanos(max(1, timeout_ns)))
            if result in (iox2.WaitSetRunResult.TerminationRequest, iox2.WaitSetRunResult.Interrupt):
                break
            self.frame_listener.try_wait()
            self.cand_listener.try_wait()
            self.take_frames()
            self.take_candidates()
            self.expire()
        for g in guards:
            g.delete()
        waitset.delete()
        self.close()
        print(f"external-postprocessor: answered {self.answered} frames, rejected {self.rejected} inputs", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default="config/planner.toml", type=Path)
    ap.add_argument("--prefix", help="iceoryx2 prefix, overriding [ipc].prefix")
    ap.add_argument("--run-file", type=Path, help="append one JSON line per answered frame")
    ap.add_argument("--contract", type=Path, default=ipc.DEFAULT_CONTRACT)
    args = ap.parse_args(argv)
    try:
        contract = ipc.Contract(args.contract)
    except ipc.ContractError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    PostProcessor(args.config, args.prefix, args.run_file, contract).run_forever()
    return 0


if __name__ == "__main__":
    sys.exit(main())
