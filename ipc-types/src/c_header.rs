//! The contract as a C header (`include/emoe_contract.h`): every message struct with static
//! asserts on its size, alignment and every field's offset, the capacities, the channel
//! indices, the service and type names, and the flag, status, reason, stage and control
//! tables. Generated from the same description as `contract.json` (so from the same tables the
//! Rust side uses), committed, and held equal to this build by a drift test; C and C++
//! consumers and post-processors include it instead of writing a layout by hand.

use serde_json::Value;

/// Where the generated header lives in the repository, relative to this crate.
pub const C_HEADER_PATH: &str = "include/emoe_contract.h";

fn c_type(ty: &str) -> String {
    match ty {
        "u8" => "uint8_t".into(),
        "i8" => "int8_t".into(),
        "u16" => "uint16_t".into(),
        "i16" => "int16_t".into(),
        "u32" => "uint32_t".into(),
        "i32" => "int32_t".into(),
        "u64" => "uint64_t".into(),
        "i64" => "int64_t".into(),
        "f32" => "float".into(),
        "f64" => "double".into(),
        other => format!("Emoe{other}"),
    }
}

/// `name` as a C macro suffix: upper case, every other character an underscore.
fn macro_name(name: &str) -> String {
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_uppercase()
            } else {
                '_'
            }
        })
        .collect()
}

/// A C string literal (the names here are ASCII; anything else is escaped).
fn c_string(s: &str) -> String {
    let mut out = String::from("\"");
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if c.is_ascii() && !c.is_ascii_control() => out.push(c),
            c => {
                let mut buf = [0u8; 4];
                for b in c.encode_utf8(&mut buf).bytes() {
                    out.push_str(&format!("\\x{b:02x}"));
                }
            }
        }
    }
    out.push('"');
    out
}

fn u64_of(v: &Value) -> u64 {
    v.as_u64().unwrap_or(0)
}

/// `#define PREFIX_NAME value` for every entry of a name -> number object, in value order.
fn defines(out: &mut String, title: &str, prefix: &str, table: &Value, hex: bool) {
    out.push_str(&format!("\n/* {title} */\n"));
    let mut rows: Vec<(String, u64)> = table
        .as_object()
        .map(|m| m.iter().map(|(k, v)| (k.clone(), u64_of(v))).collect())
        .unwrap_or_default();
    rows.sort_by(|a, b| (a.1, &a.0).cmp(&(b.1, &b.0)));
    for (name, v) in rows {
        let value = if hex {
            format!("0x{v:x}u")
        } else {
            format!("{v}u")
        };
        out.push_str(&format!("#define {prefix}{} {value}\n", macro_name(&name)));
    }
}

/// The header for the contract description `d` (what `contract_json` writes).
fn render(d: &Value) -> String {
    let mut out = String::new();
    for line in [
        "/* emoe_contract.h: the EMoE pipeline's shared-memory contract for C and C++.",
        " * GENERATED from ipc-types by `cargo run -p ipc-types --bin gen-contract`; do not edit",
        " * (a test fails when it drifts from the Rust types). The structs are the #[repr(C)]",
        " * messages of x86-64 / aarch64 Linux; every size, alignment and offset is checked below.",
        " * Check EMOE_CONTRACT_HASH against a message's contract_hash before reading it. */",
        "#ifndef EMOE_CONTRACT_H",
        "#define EMOE_CONTRACT_H",
        "",
        "#include <stddef.h>",
        "#include <stdint.h>",
        "",
        "#ifdef __cplusplus",
        "#define EMOE_STATIC_ASSERT(c, m) static_assert(c, m)",
        "#define EMOE_ALIGNOF(t) alignof(t)",
        "extern \"C\" {",
        "#else",
        "#define EMOE_STATIC_ASSERT(c, m) _Static_assert(c, m)",
        "#define EMOE_ALIGNOF(t) _Alignof(t)",
        "#endif",
    ] {
        out.push_str(line);
        out.push('\n');
    }
    let hash = d["contract_hash"].as_str().unwrap_or("0");
    out.push_str(&format!(
        "\n#define EMOE_CONTRACT_VERSION {}u\n#define EMOE_CONTRACT_HASH UINT64_C(0x{hash})\n\
         #define EMOE_CONTRACT_HASH_HEX {}\n#define EMOE_DT_S {:?}\n",
        u64_of(&d["version"]),
        c_string(hash),
        d["dt_s"].as_f64().unwrap_or(0.0)
    ));

    out.push_str("\n/* capacities */\n");
    if let Some(m) = d["capacities"].as_object() {
        for (k, v) in m {
            out.push_str(&format!("#define EMOE_{} {}u\n", macro_name(k), u64_of(v)));
        }
    }

    out.push_str(
        "\n/* channel indices of the last axis of each tensor, and the channel counts */\n",
    );
    if let Some(m) = d["channels"].as_object() {
        for (table, list) in m {
            let list = list.as_array().cloned().unwrap_or_default();
            let t = macro_name(table);
            for (i, ch) in list.iter().enumerate() {
                let name = ch["name"].as_str().unwrap_or("");
                let unit = ch["unit"].as_str().unwrap_or("");
                let meaning = ch["meaning"].as_str().unwrap_or("");
                out.push_str(&format!(
                    "#define EMOE_{t}_CH_{} {i}u /* {}{} */\n",
                    macro_name(name),
                    meaning.replace("*/", "* /"),
                    if unit.is_empty() {
                        String::new()
                    } else {
                        format!(", {unit}")
                    }
                ));
            }
            out.push_str(&format!("#define EMOE_{t}_CHANNELS {}u\n", list.len()));
        }
    }

    out.push_str("\n/* scene types (PlanCandidates.routed_scene) */\n");
    for (i, s) in d["scenes"].as_array().into_iter().flatten().enumerate() {
        out.push_str(&format!(
            "#define EMOE_SCENE_{} {i}u\n",
            macro_name(s.as_str().unwrap_or(""))
        ));
    }

    out.push_str(
        "\n/* services (the default names; config/planner.toml [services] may rename them) */\n",
    );
    for s in d["services"].as_array().into_iter().flatten() {
        let key = macro_name(s["key"].as_str().unwrap_or(""));
        out.push_str(&format!(
            "#define EMOE_SERVICE_{key} {}\n",
            c_string(s["default_name"].as_str().unwrap_or(""))
        ));
    }
    out.push_str("\n/* iceoryx2 payload type names of the messages */\n");
    if let Some(m) = d["type_names"].as_object() {
        for (msg, t) in m {
            out.push_str(&format!(
                "#define EMOE_TYPE_NAME_{} {}\n",
                macro_name(msg),
                c_string(t.as_str().unwrap_or(""))
            ));
        }
    }

    defines(
        &mut out,
        "Header.flags bits",
        "EMOE_FLAG_",
        &d["header_flags"],
        true,
    );
    defines(
        &mut out,
        "SafeTrajectory.status",
        "EMOE_PLAN_STATUS_",
        &d["plan_status"],
        false,
    );
    defines(
        &mut out,
        "SafeTrajectory.reasons bits",
        "EMOE_REASON_",
        &d["reasons"],
        true,
    );
    defines(
        &mut out,
        "Header.stamps index of each stage",
        "EMOE_STAGE_",
        &d["stages"],
        false,
    );
    defines(
        &mut out,
        "object types (FrameAgent.agent_type, TrackedObject.object_type)",
        "EMOE_OBJECT_TYPE_",
        &d["object_types"],
        false,
    );
    let control = &d["control"];
    out.push_str(&format!(
        "\n/* the inference control service */\n#define EMOE_CONTROL_PATH_CAP {}u\n\
         #define EMOE_CONTROL_MESSAGE_CAP {}u\n",
        u64_of(&control["path_cap"]),
        u64_of(&control["message_cap"])
    ));
    defines(
        &mut out,
        "ControlRequest.kind",
        "EMOE_CONTROL_KIND_",
        &control["kinds"],
        false,
    );
    defines(
        &mut out,
        "ControlResponse.status",
        "EMOE_CONTROL_STATUS_",
        &control["status"],
        false,
    );
    defines(
        &mut out,
        "ControlResponse.error",
        "EMOE_CONTROL_ERROR_",
        &control["errors"],
        false,
    );

    out.push_str("\n/* the structs, dependencies first */\n");
    let mut asserts = String::new();
    for s in d["layouts"].as_array().into_iter().flatten() {
        let name = s["name"].as_str().unwrap_or("");
        let c_name = c_type(name);
        out.push_str(&format!("\ntypedef struct {c_name} {{\n"));
        for f in s["fields"].as_array().into_iter().flatten() {
            let field = f["name"].as_str().unwrap_or("");
            let ty = c_type(f["ty"].as_str().unwrap_or(""));
            let dims: String = f["shape"]
                .as_array()
                .into_iter()
                .flatten()
                .map(|n| format!("[{}]", u64_of(n)))
                .collect();
            out.push_str(&format!("    {ty} {field}{dims};\n"));
            asserts.push_str(&format!(
                "EMOE_STATIC_ASSERT(offsetof({c_name}, {field}) == {}, \"{c_name}.{field} offset\");\n",
                u64_of(&f["offset"])
            ));
        }
        out.push_str(&format!("}} {c_name};\n"));
        asserts.push_str(&format!(
            "EMOE_STATIC_ASSERT(sizeof({c_name}) == {}, \"{c_name} size\");\n\
             EMOE_STATIC_ASSERT(EMOE_ALIGNOF({c_name}) == {}, \"{c_name} alignment\");\n",
            u64_of(&s["size"]),
            u64_of(&s["align"])
        ));
    }
    out.push_str(
        "\n/* the layout checks: a compiler that lays these out otherwise stops here */\n",
    );
    out.push_str(&asserts);
    out.push_str(
        "\n#ifdef __cplusplus\n} /* extern \"C\" */\n#endif\n\n#endif /* EMOE_CONTRACT_H */\n",
    );
    out
}

/// The C header of this build's contract, as committed at [`C_HEADER_PATH`].
pub fn c_header() -> String {
    let d: Value = serde_json::from_str(&crate::contract_json()).unwrap_or(Value::Null);
    render(&d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn committed_c_header_matches_this_build() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(C_HEADER_PATH);
        let on_disk = std::fs::read_to_string(&path)
            .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
        assert!(
            on_disk == c_header(),
            "{} drifted from ipc-types: run `cargo run -p ipc-types --bin gen-contract`",
            path.display()
        );
    }

    #[test]
    fn every_message_and_its_size_is_in_the_header() {
        let h = c_header();
        for (msg, _) in crate::layout::MESSAGE_TYPE_NAMES {
            assert!(h.contains(&format!("}} Emoe{msg};")), "{msg}");
        }
        assert!(h.contains(&format!(
            "sizeof(EmoeSafeTrajectory) == {}",
            core::mem::size_of::<crate::SafeTrajectory>()
        )));
        assert!(h.contains(&format!(
            "#define EMOE_CONTRACT_HASH UINT64_C(0x{})",
            crate::contract_hash_hex()
        )));
        assert!(h.contains("#define EMOE_REASON_COLLISION_RISK 0x80u"));
    }

    #[test]
    fn names_become_macros() {
        assert_eq!(macro_name("perception-adapter"), "PERCEPTION_ADAPTER");
        assert_eq!(c_string("a\"b"), "\"a\\\"b\"");
        assert_eq!(c_type("f32"), "float");
        assert_eq!(c_type("Header"), "EmoeHeader");
    }
}
