"""The pipeline's messages as ctypes structures, built from the generated contract
(``models/emoe/contract.json``, section ``layouts``) so a Python process maps the same shared
memory as the Rust stages without a hand-written copy of any layout.

Every structure is checked against the contract on construction: each field's offset and the
struct's size and alignment must equal what ``ipc-types`` compiled, else ``ContractError``.
The classes carry ``type_name()`` (the Rust ``#[type_name]``) so iceoryx2's Python binding
connects to the Rust services.
"""

from __future__ import annotations

import ctypes
import json
from pathlib import Path
from typing import Any

DEFAULT_CONTRACT = Path(__file__).resolve().parents[3] / "models" / "emoe" / "contract.json"

_PRIMITIVES = {
    "u8": ctypes.c_uint8,
    "i8": ctypes.c_int8,
    "u16": ctypes.c_uint16,
    "i16": ctypes.c_int16,
    "u32": ctypes.c_uint32,
    "i32": ctypes.c_int32,
    "u64": ctypes.c_uint64,
    "i64": ctypes.c_int64,
    "f32": ctypes.c_float,
    "f64": ctypes.c_double,
}


class ContractError(RuntimeError):
    """The contract file is missing, malformed, or disagrees with the ctypes layout."""


class Contract:
    """The generated contract: capacities, channel tables, ctypes message classes."""

    def __init__(self, path: str | Path = DEFAULT_CONTRACT):
        self.path = Path(path)
        try:
            self.raw: dict[str, Any] = json.loads(self.path.read_text(encoding="utf-8"))
        except FileNotFoundError as e:
            raise ContractError(f"contract file {self.path} not found") from e
        except json.JSONDecodeError as e:
            raise ContractError(f"contract file {self.path} is not JSON: {e}") from e
        for key in ("layouts", "type_names", "contract_hash", "capacities"):
            if key not in self.raw:
                raise ContractError(f"{self.path}: no '{key}' section (regenerate it with gen-contract)")
        self.contract_hash = int(self.raw["contract_hash"], 16)
        self.caps: dict[str, int] = self.raw["capacities"]
        self.structs: dict[str, type[ctypes.Structure]] = {}
        for layout in self.raw["layouts"]:
            self.structs[layout["name"]] = self._build(layout)
        for message, type_name in self.raw["type_names"].items():
            cls = self.structs[message]
            cls.type_name = staticmethod(lambda tn=type_name: tn)  # type: ignore[attr-defined]

    def _elem(self, ty: str) -> Any:
        if ty in _PRIMITIVES:
            return _PRIMITIVES[ty]
        if ty in self.structs:
            return self.structs[ty]
        raise ContractError(f"{self.path}: field type {ty!r} is neither primitive nor an earlier struct")

    def _build(self, layout: dict[str, Any]) -> type[ctypes.Structure]:
        fields = []
        for f in layout["fields"]:
            t = self._elem(f["ty"])
            for n in reversed(f["shape"]):
                t = t * n
            fields.append((f["name"], t))
        cls = type(layout["name"], (ctypes.Structure,), {"_fields_": fields})
        for f in layout["fields"]:
            got = getattr(cls, f["name"]).offset
            if got != f["offset"]:
                raise ContractError(f"{layout['name']}.{f['name']}: ctypes offset {got} != contract {f['offset']}")
        if ctypes.sizeof(cls) != layout["size"] or ctypes.alignment(cls) != layout["align"]:
            raise ContractError(
                f"{layout['name']}: ctypes size/align {ctypes.sizeof(cls)}/{ctypes.alignment(cls)} "
                f"!= contract {layout['size']}/{layout['align']}"
            )
        return cls

    def __getattr__(self, name: str) -> type[ctypes.Structure]:
        structs = self.__dict__.get("structs", {})
        if name in structs:
            return structs[name]
        raise AttributeError(name)

    # --- the named codes of the contract (ipc_types' tables; no copy on this side) ----------

    def _code(self, section: str, name: str) -> int:
        table = self.raw.get(section)
        if not isinstance(table, dict):
            raise ContractError(f"{self.path}: no '{section}' section (regenerate it with gen-contract)")
        if name not in table:
            raise ContractError(f"{self.path}: no {name!r} in '{section}' (it has {sorted(table)})")
        return int(table[name])

    def reason(self, name: str) -> int:
        """The bit of a ``SafeTrajectory.reasons`` reason, by its name (``"no_candidates"``)."""
        return self._code("reasons", name)

    def reason_names(self, bits: int) -> list[str]:
        """The names of the reason bits set in ``bits``, in the table's order."""
        return [n for n, b in sorted(self.raw["reasons"].items(), key=lambda kv: kv[1]) if bits & b]

    def status(self, name: str) -> int:
        """A ``SafeTrajectory.status`` code, by its name (``"candidate"``, ``"stop"``, ...)."""
        return self._code("plan_status", name)

    def status_name(self, code: int) -> str:
        for n, c in self.raw["plan_status"].items():
            if c == code:
                return n
        return "unknown"

    def flag(self, name: str) -> int:
        """A header flag bit, by its name (``"FALLBACK"``)."""
        return self._code("header_flags", name)

    def stage(self, name: str) -> int:
        """The index of a stage in ``Header.stamps`` (``"safety"``)."""
        return self._code("stages", name)

    def channel(self, table: str, name: str) -> int:
        for i, ch in enumerate(self.raw["channels"][table]):
            if ch["name"] == name:
                return i
        raise ContractError(f"{self.path}: no channel {name!r} in table {table!r}")




# --- opening the pipeline's services (the iceoryx2 package, imported on use) ---------------


def open_link(node: Any, name: str, payload: type, ipc_cfg: dict[str, Any], history: int = 0) -> Any:
    """The publish-subscribe service ``name`` with the links' own settings (``[ipc]`` of
    ``config/planner.toml``): no safe overflow, the buffer and borrow sizes, ``history`` samples
    (the PerceptionFrame link keeps ``[ipc].frame_history``; every other link 0), the port and
    node counts. Opened or created, so the start order does not matter."""
    import iceoryx2 as iox2

    return (
        node.service_builder(iox2.ServiceName.new(name))
        .publish_subscribe(payload)
        .enable_safe_overflow(False)
        .subscriber_max_buffer_size(ipc_cfg.get("subscriber_buffer", 4))
        .subscriber_max_borrowed_samples(ipc_cfg.get("subscriber_max_borrowed", 4))
        .history_size(history)
        .max_subscribers(ipc_cfg.get("max_subscribers", 4))
        .max_publishers(ipc_cfg.get("max_publishers", 2))
        .max_nodes(ipc_cfg.get("max_nodes", 8))
        .open_or_create()
    )


def open_link_events(node: Any, name: str, ipc_cfg: dict[str, Any]) -> Any:
    """The event service beside link ``name`` (a notifier per publisher, a listener per
    subscriber), with the links' settings."""
    import iceoryx2 as iox2

    return (
        node.service_builder(iox2.ServiceName.new(name))
        .event()
        .max_notifiers(ipc_cfg.get("max_publishers", 2))
        .max_listeners(ipc_cfg.get("max_subscribers", 4))
        .max_nodes(ipc_cfg.get("max_nodes", 8))
        .open_or_create()
    )
