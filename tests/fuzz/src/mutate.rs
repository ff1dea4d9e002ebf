//! The mutations: JSON values, bytes, TOML lines, message fields by the contract's layout.

use std::collections::HashMap;

use ipc_types::StructLayout;
use serde_json::Value;

/// SplitMix64: small, fast, and the same sequence on every platform (reproducible inputs).
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed ^ 0x5851_f42d_4c95_7f2d)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in `0..n` (0 when n is 0).
    pub fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.next_u64() % n as u64) as usize
        }
    }

    pub fn chance(&mut self, p: f64) -> bool {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64 <= p
    }
}

const SPECIAL_F64: [f64; 14] = [
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
    0.0,
    -0.0,
    1e300,
    -1e300,
    1e-310,
    1e9,
    -1e9,
    -1.0,
    0.5,
    3.2e38,
    4.0e38,
];

const SPECIAL_U64: [u64; 10] = [
    0,
    1,
    2,
    255,
    256,
    u32::MAX as u64,
    u32::MAX as u64 + 1,
    i64::MAX as u64,
    u64::MAX,
    1 << 40,
];

/// A value for a JSON slot: another type, an extreme number, a long string, ...
fn json_value(rng: &mut Rng) -> Value {
    match rng.below(12) {
        0 => Value::Null,
        1 => Value::Bool(rng.chance(0.5)),
        2 => Value::from(-1),
        3 => Value::from(u64::MAX),
        4 => Value::from(i64::MIN),
        5 => serde_json::Number::from_f64(1e300).map_or(Value::Null, Value::Number),
        6 => serde_json::Number::from_f64(-1e-300).map_or(Value::Null, Value::Number),
        7 => Value::String(String::new()),
        8 => Value::String("x".repeat(1 + rng.below(300))),
        9 => Value::Array(Vec::new()),
        10 => Value::Object(Default::default()),
        _ => Value::from(rng.next_u64() as i64 % 100_000),
    }
}

/// Picks a random node of `v` (depth-first walk with random descent) and changes it.
fn mutate_json(v: &mut Value, rng: &mut Rng, depth: usize) {
    let descend = depth < 12 && rng.chance(0.85);
    match v {
        Value::Object(map) if descend && !map.is_empty() => {
            let keys: Vec<String> = map.keys().cloned().collect();
            let k = &keys[rng.below(keys.len())];
            match rng.below(10) {
                0 => {
                    map.remove(k);
                }
                1 => {
                    map.insert(format!("{k}_unknown"), json_value(rng));
                }
                _ => {
                    if let Some(child) = map.get_mut(k) {
                        mutate_json(child, rng, depth + 1);
                    }
                }
            }
        }
        Value::Array(items) if descend && !items.is_empty() => match rng.below(10) {
            0 => {
                let n = rng.below(items.len());
                items.truncate(n);
            }
            1 => {
                let i = rng.below(items.len());
                let copy = items[i].clone();
                // grown past what any capacity holds, sometimes
                let times = if rng.chance(0.2) {
                    2000
                } else {
                    1 + rng.below(4)
                };
                for _ in 0..times {
                    items.push(copy.clone());
                }
            }
            2 => {
                let i = rng.below(items.len());
                items.remove(i);
            }
            _ => {
                let i = rng.below(items.len());
                mutate_json(&mut items[i], rng, depth + 1);
            }
        },
        Value::Number(n) if rng.chance(0.7) => {
            let x = n.as_f64().unwrap_or(0.0);
            let y = match rng.below(6) {
                0 => -x,
                1 => x * 1e6,
                2 => x + 1.0,
                3 => x.trunc(),
                4 => (x * 1e3).round() / 7.0,
                _ => x - 1.0,
            };
            *v = serde_json::Number::from_f64(y).map_or(Value::Null, Value::Number);
        }
        _ => *v = json_value(rng),
    }
}

/// Byte-level mutations: flips, overwrites, cuts, repeats, splices.
pub fn mutate_bytes(bytes: &mut Vec<u8>, rng: &mut Rng) {
    if bytes.is_empty() {
        bytes.push(rng.next_u64() as u8);
        return;
    }
    let n = bytes.len();
    match rng.below(8) {
        0 => {
            let i = rng.below(n);
            bytes[i] ^= 1 << rng.below(8);
        }
        1 => {
            let i = rng.below(n);
            bytes[i] = [0u8, 0xff, 0x7f, 0x80, b'"', b'{', b'9', b'-'][rng.below(8)];
        }
        2 => bytes.truncate(rng.below(n)),
        3 => {
            let i = rng.below(n);
            let len = (1 + rng.below(64)).min(n - i);
            let chunk = bytes[i..i + len].to_vec();
            let at = rng.below(n);
            bytes.splice(at..at, chunk);
        }
        4 => {
            let i = rng.below(n);
            let len = (1 + rng.below(256)).min(n - i);
            bytes.drain(i..i + len);
        }
        5 => {
            // a varint / length prefix made huge
            let i = rng.below(n);
            let len = 8.min(n - i);
            for b in &mut bytes[i..i + len] {
                *b = 0xff;
            }
        }
        6 => {
            let i = rng.below(n);
            let v = rng.next_u64().to_ne_bytes();
            let len = 8.min(n - i);
            bytes[i..i + len].copy_from_slice(&v[..len]);
        }
        _ => {
            let at = rng.below(n + 1);
            let extra: Vec<u8> = (0..1 + rng.below(16))
                .map(|_| rng.next_u64() as u8)
                .collect();
            bytes.splice(at..at, extra);
        }
    }
}

/// A JSON input from one of `seeds`: usually structural (1-3 value changes, re-serialised),
/// sometimes byte-level on the text.
pub fn json_input(seeds: &[(Value, Vec<u8>)], rng: &mut Rng) -> Vec<u8> {
    let (value, text) = &seeds[rng.below(seeds.len())];
    if rng.chance(0.75) {
        let mut v = value.clone();
        for _ in 0..1 + rng.below(3) {
            mutate_json(&mut v, rng, 0);
        }
        serde_json::to_vec(&v).unwrap_or_default()
    } else {
        let mut b = text.clone();
        for _ in 0..1 + rng.below(4) {
            mutate_bytes(&mut b, rng);
        }
        b
    }
}

/// A byte input from one of `seeds`, 1-4 byte mutations.
pub fn byte_input(seeds: &[Vec<u8>], rng: &mut Rng) -> Vec<u8> {
    let mut b = seeds[rng.below(seeds.len())].clone();
    for _ in 0..1 + rng.below(4) {
        mutate_bytes(&mut b, rng);
    }
    b
}

/// A model file: the seed with byte mutations; a quarter of them only in the first 4 KiB
/// (the header and graph structure, where the ONNX check looks), the rest anywhere (weights).
pub fn model_input(seed: &[u8], rng: &mut Rng) -> Vec<u8> {
    let mut b = seed.to_vec();
    for _ in 0..1 + rng.below(3) {
        if rng.chance(0.25) && b.len() > 4096 {
            let mut head = b[..4096].to_vec();
            mutate_bytes(&mut head, rng);
            b.splice(..4096, head);
        } else {
            mutate_bytes(&mut b, rng);
        }
    }
    b
}

/// planner.toml: lines dropped, duplicated or given another value; or bytes changed.
pub fn toml_input(seed: &str, rng: &mut Rng) -> Vec<u8> {
    if rng.chance(0.3) {
        let mut b = seed.as_bytes().to_vec();
        for _ in 0..1 + rng.below(3) {
            mutate_bytes(&mut b, rng);
        }
        return b;
    }
    let mut lines: Vec<String> = seed.lines().map(str::to_string).collect();
    for _ in 0..1 + rng.below(3) {
        if lines.is_empty() {
            break;
        }
        let i = rng.below(lines.len());
        match rng.below(6) {
            0 => {
                lines.remove(i);
            }
            1 => {
                let l = lines[i].clone();
                lines.insert(i, l);
            }
            2 => lines.insert(i, "unknown_key = 1".into()),
            3 => lines.insert(i, "[unknown_section]".into()),
            _ => {
                if let Some((k, _)) = lines[i].split_once('=') {
                    let v = [
                        "-1",
                        "0",
                        "1e309",
                        "nan",
                        "inf",
                        "\"\"",
                        "\"x\"",
                        "[]",
                        "true",
                        "18446744073709551616",
                        "-9223372036854775808",
                        "{}",
                        "0.000001",
                        "\"../../../../etc/passwd\"",
                        "99999999999",
                    ][rng.below(15)];
                    lines[i] = format!("{k}= {v}");
                }
            }
        }
    }
    let mut text = lines.join("\n");
    text.push('\n');
    text.into_bytes()
}

/// A leaf of a message layout: where a primitive array lies.
#[derive(Debug, Clone)]
struct Leaf {
    offset: usize,
    ty: String,
    count: usize,
}

/// Picks a leaf of struct `name` the way a field would be hit: a top-level field uniformly,
/// then one element of an array of structs, down to a primitive.
fn pick_leaf(layouts: &HashMap<String, StructLayout>, name: &str, rng: &mut Rng) -> Option<Leaf> {
    let mut base = 0usize;
    let mut s = layouts.get(name)?;
    loop {
        let f = &s.fields[rng.below(s.fields.len())];
        let count: usize = f.shape.iter().product();
        if ipc_types::primitive_size(&f.ty).is_some() {
            return Some(Leaf {
                offset: base + f.offset,
                ty: f.ty.clone(),
                count: count.max(1),
            });
        }
        let inner = layouts.get(&f.ty)?;
        let i = rng.below(count.max(1));
        base += f.offset + i * inner.size;
        s = inner;
    }
}

/// Writes `bytes` at `offset` into `msg`.
fn poke<T: ipc_types::Zeroable>(msg: &mut T, offset: usize, bytes: &[u8]) {
    let size = std::mem::size_of::<T>();
    if offset + bytes.len() > size {
        return;
    }
    // SAFETY: `T: Zeroable` is a repr(C) message made of integers, floats and arrays of them
    // (the trait's contract), for which every bit pattern is a valid value; the write stays
    // inside the value (checked above) and only writes, never reads, bytes (padding included).
    unsafe {
        let p = (msg as *mut T).cast::<u8>().add(offset);
        std::ptr::copy_nonoverlapping(bytes.as_ptr(), p, bytes.len());
    }
}

/// 1-4 field mutations of message `msg` (layout `name`): a field chosen by the contract's
/// layout table gets an extreme, non-finite, off-by-one or random value; sometimes a raw byte
/// anywhere.
pub fn message<T: ipc_types::Zeroable>(
    msg: &mut T,
    name: &str,
    layouts: &HashMap<String, StructLayout>,
    rng: &mut Rng,
) {
    for _ in 0..1 + rng.below(4) {
        if rng.chance(0.1) {
            let at = rng.below(std::mem::size_of::<T>());
            poke(msg, at, &[rng.next_u64() as u8]);
            continue;
        }
        let Some(leaf) = pick_leaf(layouts, name, rng) else {
            return;
        };
        let size = ipc_types::primitive_size(&leaf.ty).unwrap_or(1);
        let elem = rng.below(leaf.count.max(1));
        let at = leaf.offset + elem * size;
        let random = rng.next_u64();
        let special_u = SPECIAL_U64[rng.below(SPECIAL_U64.len())];
        let special_f = SPECIAL_F64[rng.below(SPECIAL_F64.len())];
        let use_random = rng.chance(0.2);
        match leaf.ty.as_str() {
            "f32" => {
                let v = if use_random {
                    f32::from_bits(random as u32)
                } else {
                    special_f as f32
                };
                poke(msg, at, &v.to_ne_bytes());
            }
            "f64" => {
                let v = if use_random {
                    f64::from_bits(random)
                } else {
                    special_f
                };
                poke(msg, at, &v.to_ne_bytes());
            }
            _ => {
                let v = if use_random { random } else { special_u };
                poke(msg, at, &v.to_ne_bytes()[..size]);
            }
        }
    }
}
