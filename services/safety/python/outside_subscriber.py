"""An outside subscriber of ``emoe/safe_trajectory`` in Python: the recipe of
``docs/outside-clients.md``.

It may start before the planner, after it, or stay across planner restarts: it opens the
services with the links' own settings (``open_or_create``), so whichever process comes first
creates them the way every stage needs them. It prints one line per plan received
(``frame <id> status <s> flags <f>``) and stops after ``--frames`` plans (or on Ctrl-C).

    python services/safety/python/outside_subscriber.py --config config/planner.toml [--frames N]
"""

from __future__ import annotations

import argparse
import sys
import tomllib
from pathlib import Path

import iceoryx2 as iox2

sys.path.insert(0, str(Path(__file__).resolve().parent))
import emoe_ipc as ipc  # noqa: E402


def open_plans(config_path: Path, prefix: str | None, contract: ipc.Contract):
    """Node, subscriber and listener of the SafeTrajectory link, opened so that order does not matter."""
    cfg = tomllib.loads(config_path.read_text(encoding="utf-8"))
    ipc_cfg, services = cfg["ipc"], cfg["services"]
    config = iox2.config.from_file(iox2.FilePath.new(str(config_path.parent / ipc_cfg["iceoryx2_config"])))
    config.global_cfg.prefix = iox2.FileName.new(prefix or ipc_cfg["prefix"])
    node = (
        iox2.NodeBuilder.new()
        .name(iox2.NodeName.new("outside-subscriber"))
        .config(config)
        .signal_handling_mode(iox2.SignalHandlingMode.HandleTerminationRequests)
        .create(iox2.ServiceType.Ipc)
    )
    name = services["safe_trajectory"]
    # the links' values ([ipc] of planner.toml); history 0 on every link but PerceptionFrame (3)
    plans = ipc.open_link(node, name, contract.SafeTrajectory, ipc_cfg)
    subscriber = plans.subscriber_builder().buffer_size(ipc_cfg.get("subscriber_buffer", 4)).create()
    listener = ipc.open_link_events(node, name, ipc_cfg).listener_builder().create()
    return node, subscriber, listener


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default="config/planner.toml", type=Path)
    ap.add_argument("--prefix", help="iceoryx2 prefix, overriding [ipc].prefix")
    ap.add_argument("--frames", type=int, default=0, help="stop after this many plans (0: never)")
    ap.add_argument("--contract", type=Path, default=ipc.DEFAULT_CONTRACT)
    args = ap.parse_args(argv)
    contract = ipc.Contract(args.contract)
    node, subscriber, listener = open_plans(args.config, args.prefix, contract)
    print("outside-subscriber: ready", flush=True)
    waitset = iox2.WaitSetBuilder.new().create(iox2.ServiceType.Ipc)
    guard = waitset.attach_notification(listener)
    received = 0
    while args.frames == 0 or received < args.frames:
        # wake on the safety stage's notifier, or every 100 ms: each receive also attaches the
        # subscriber to a publisher that appeared since (until then a full buffer drops samples)
        _, result = waitset.wait_and_process_with_timeout(iox2.Duration.from_millis(100))
        if result in (iox2.WaitSetRunResult.TerminationRequest, iox2.WaitSetRunResult.Interrupt):
            break
        listener.try_wait()
        while (sample := subscriber.receive()) is not None:
            plan = sample.payload().contents
            print(f"frame {plan.header.frame_id} status {plan.status} flags {plan.header.flags}", flush=True)
            sample.delete()
            received += 1
    guard.delete()
    waitset.delete()
    del subscriber, listener, node
    return 0


if __name__ == "__main__":
    sys.exit(main())
