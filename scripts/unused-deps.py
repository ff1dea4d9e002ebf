#!/usr/bin/env python3
"""Unused-dependency check of the workspace (issue 16): every dependency a member's Cargo.toml
declares ([dependencies], [dev-dependencies], [build-dependencies]) must be named in that
member's Rust sources (`name::`, `use name`, `extern crate name`, with '-' read as '_').

    python3 scripts/unused-deps.py            # exit 1 and one line per unused dependency

A dependency that is needed without being named (a feature switch, a linker-only crate) is
listed in the member's Cargo.toml under [package.metadata.unused-deps] ignore = ["name"], with
the reason in a comment. Stdlib only (tomllib), so CI needs nothing installed for it."""
from __future__ import annotations

import re
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TABLES = ("dependencies", "dev-dependencies", "build-dependencies")


def members() -> list[Path]:
    ws = tomllib.loads((ROOT / "Cargo.toml").read_text())["workspace"]["members"]
    return [ROOT / m for m in ws]


def declared(manifest: dict) -> dict[str, str]:
    """Dependency key -> the crate name the sources use."""
    out: dict[str, str] = {}
    for table in TABLES:
        for key, spec in manifest.get(table, {}).items():
            # a renamed dependency (`key = { package = "..." }`) is named by its key too
            out[key] = key.replace("-", "_")
    return out


def sources(crate: Path) -> str:
    text = []
    for path in sorted(crate.rglob("*.rs")):
        rel = path.relative_to(crate)
        if rel.parts and rel.parts[0] == "target":
            continue
        # a nested member (tests/fuzz inside tests) is checked on its own
        if any((crate / Path(*rel.parts[:i]) / "Cargo.toml").exists() for i in range(1, len(rel.parts))):
            continue
        text.append(path.read_text(errors="replace"))
    return "\n".join(text)


def main() -> int:
    unused = []
    for crate in members():
        manifest = tomllib.loads((crate / "Cargo.toml").read_text())
        ignore = set(manifest.get("package", {}).get("metadata", {}).get("unused-deps", {}).get("ignore", []))
        text = sources(crate)
        for key, name in declared(manifest).items():
            if key in ignore:
                continue
            if not re.search(rf"(?<![A-Za-z0-9_]){re.escape(name)}\s*::|\buse\s+{re.escape(name)}\b|\bextern\s+crate\s+{re.escape(name)}\b", text):
                unused.append(f"{crate.relative_to(ROOT)}/Cargo.toml: `{key}` is declared but not used in its sources")
    for line in unused:
        print(line)
    sys.stdout.flush()
    if unused:
        print(f"{len(unused)} unused dependencies: remove them, or list a needed one under "
              "[package.metadata.unused-deps] ignore with the reason", file=sys.stderr)
        return 1
    print(f"unused-deps: {len(members())} members, every declared dependency is used")
    return 0


if __name__ == "__main__":
    sys.exit(main())
