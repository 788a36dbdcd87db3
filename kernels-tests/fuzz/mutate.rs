//! Mutations: bytes (bit flips, interesting bytes and numbers, insert / delete / duplicate /
//! splice / truncate), text (numbers replaced by 0, -1, 1e30, 3.4e38, NaN, inf, huge
//! integers, ...; lines deleted, duplicated, swapped, inserted from a dictionary), JSON
//! (values replaced, removed, duplicated, retyped, wrapped), safetensors (header fields,
//! tensor elements, the length prefix), PNG (IHDR fields, chunks; CRCs recomputed), JPEG
//! (frame dimensions) and archives (one file mutated by its kind, files dropped or swapped).

use super::{archive, unarchive, Rng};
use serde_json::{json, Map, Value};

pub const INTERESTING_BYTES: [u8; 10] = [0, 1, 0x7f, 0x80, 0xff, 0xfe, 0x20, 0x0a, b'0', b'-'];

pub const INTERESTING_INTS: [i64; 26] = [
    0,
    1,
    -1,
    2,
    3,
    8,
    16,
    21,
    255,
    256,
    778,
    1538,
    3106,
    65535,
    65536,
    16384,
    16385,
    20000,
    0x7fff_ffff,
    -0x8000_0000,
    0xffff_ffff,
    1 << 32,
    1 << 40,
    1 << 53,
    i64::MAX,
    i64::MIN,
];

pub const INTERESTING_F32: [f32; 18] = [
    0.0,
    -0.0,
    1.0,
    -1.0,
    0.5,
    2.0,
    1e4,
    1e5,
    1e30,
    -1e30,
    3.4e38,
    -3.4e38,
    f32::MIN_POSITIVE,
    1e-45,
    f32::NAN,
    f32::INFINITY,
    f32::NEG_INFINITY,
    1e-30,
];

/// Number spellings that replace numbers in text (JSON, OBJ, PLY, boxes).
pub const NUMBER_TOKENS: [&str; 46] = [
    "0",
    "-1",
    "1",
    "2",
    "0.5",
    "-0",
    "0.0",
    "1e30",
    "-1e30",
    "3.4e38",
    "-3.4e38",
    "1e39",
    "1e308",
    "1e309",
    "-1e309",
    "5e-324",
    "1e-45",
    "1e-300",
    "NaN",
    "nan",
    "-nan",
    "inf",
    "-inf",
    "Infinity",
    "-Infinity",
    "99999999999999999999",
    "18446744073709551615",
    "18446744073709551616",
    "9223372036854775807",
    "-9223372036854775808",
    "-9223372036854775809",
    "4294967295",
    "4294967296",
    "2147483648",
    "-2147483649",
    "65536",
    "16385",
    "1e4",
    "10001",
    "778",
    "3106",
    "1538",
    "1.5",
    "+1",
    "1e",
    ".",
];

/// Strings that replace strings in JSON (paths, names, dtypes).
pub const STRING_TOKENS: [&str; 40] = [
    "",
    "a",
    "right",
    "left",
    "mug",
    "glass",
    "plate",
    "pan",
    "bottle",
    "box",
    "custom",
    "../",
    "../../../../../../etc/hostname",
    "/dev/zero",
    "/dev/null",
    "/dev/stdin",
    "/",
    ".",
    "..",
    "é\u{0}",
    "sample.json",
    "image.png",
    "hand_mask.png",
    "object_mask.png",
    "occlusion_mask.png",
    "object.obj",
    "scale.json",
    "hand.obj",
    "hand.ply",
    "F32",
    "F16",
    "BF16",
    "F64",
    "I64",
    "I32",
    "U8",
    "BOOL",
    "true",
    "1",
    "xxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxx",
];

/// A position in `0..=len`, half of the time in the first 256 bytes (headers).
fn pos(rng: &mut Rng, len: usize) -> usize {
    if rng.one_in(2) {
        rng.below(len.min(256) + 1)
    } else {
        rng.below(len + 1)
    }
}

/// A range `[a, b)` inside `0..len` of length 1..=max (empty when `len` is 0).
fn span(rng: &mut Rng, len: usize, max: usize) -> (usize, usize) {
    if len == 0 {
        return (0, 0);
    }
    let a = pos(rng, len - 1);
    let n = 1 + rng.below(max.min(len - a));
    (a, a + n)
}

fn interesting_int(rng: &mut Rng) -> i64 {
    *rng.pick(&INTERESTING_INTS)
}

/// One byte-level mutation.
pub fn bytes(rng: &mut Rng, data: &[u8], others: &[Vec<u8>]) -> Vec<u8> {
    let mut d = data.to_vec();
    let len = d.len();
    match rng.below(14) {
        0 if len > 0 => {
            let p = pos(rng, len - 1);
            d[p] ^= 1 << rng.below(8);
        }
        1 if len > 0 => {
            let p = pos(rng, len - 1);
            d[p] = *rng.pick(&INTERESTING_BYTES);
        }
        2 if len > 0 => {
            let p = pos(rng, len - 1);
            d[p] = rng.next_u64() as u8;
        }
        3 => {
            let p = pos(rng, len);
            let n = rng.range(1, 16);
            let ins: Vec<u8> = (0..n)
                .map(|_| {
                    if rng.one_in(2) {
                        *rng.pick(&INTERESTING_BYTES)
                    } else {
                        rng.next_u64() as u8
                    }
                })
                .collect();
            d.splice(p..p, ins);
        }
        4 if len > 0 => {
            let (a, b) = span(rng, len, 64);
            d.drain(a..b);
        }
        5 if len > 0 => {
            let (a, b) = span(rng, len, 256);
            let copy = d[a..b].to_vec();
            let p = pos(rng, len);
            d.splice(p..p, copy);
        }
        6 if !others.is_empty() => {
            let o = rng.pick(others);
            let a = rng.below(len + 1);
            let b = rng.below(o.len() + 1);
            d.truncate(a);
            d.extend_from_slice(&o[b..]);
        }
        7 if len > 0 => {
            d.truncate(rng.below(len));
        }
        8 if len > 0 => {
            let width = *rng.pick(&[1usize, 2, 4, 8]);
            let v = interesting_int(rng);
            let le = v.to_le_bytes();
            let be = v.to_be_bytes();
            let src: Vec<u8> = if rng.one_in(2) {
                le[..width].to_vec()
            } else {
                be[8 - width..].to_vec()
            };
            let p = pos(rng, len - 1);
            for (k, b) in src.iter().enumerate() {
                if let Some(x) = d.get_mut(p + k) {
                    *x = *b;
                }
            }
        }
        9 if len >= 4 => {
            let p = pos(rng, len - 4) & !3;
            let v = rng.pick(&INTERESTING_F32).to_le_bytes();
            d[p..p + 4].copy_from_slice(&v);
        }
        10 if len >= 8 => {
            let p = pos(rng, len - 8);
            let v = (*rng.pick(&INTERESTING_F32) as f64).to_le_bytes();
            d[p..p + 8].copy_from_slice(&v);
        }
        11 => {
            let p = pos(rng, len);
            let tok = if rng.one_in(2) {
                rng.pick(&NUMBER_TOKENS).as_bytes()
            } else {
                rng.pick(&STRING_TOKENS).as_bytes()
            };
            d.splice(p..p, tok.iter().copied());
        }
        12 if len > 1 => {
            let (a, b) = span(rng, len, 64);
            let copy = d[a..b].to_vec();
            let p = rng.below(len - 1);
            for (k, x) in copy.iter().enumerate() {
                if let Some(y) = d.get_mut(p + k) {
                    *y = *x;
                }
            }
        }
        _ => {
            // Repeat a range many times (long inputs, e.g. deep nesting or long lines).
            if len > 0 {
                let (a, b) = span(rng, len, 8);
                let copy = d[a..b].to_vec();
                let times = rng.range(2, 512);
                let p = pos(rng, len);
                let rep: Vec<u8> = copy
                    .iter()
                    .copied()
                    .cycle()
                    .take(copy.len() * times)
                    .collect();
                d.splice(p..p, rep);
            }
        }
    }
    d
}

/// Byte spans of the numbers in `s` (a digit, or a sign or point followed by a digit, then
/// digits, points, exponents and signs).
pub fn number_spans(s: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < s.len() {
        let starts = s[i].is_ascii_digit()
            || ((s[i] == b'-' || s[i] == b'+' || s[i] == b'.')
                && s.get(i + 1).is_some_and(|c| c.is_ascii_digit()));
        let prev_ok = i == 0 || !(s[i - 1].is_ascii_alphanumeric() || s[i - 1] == b'_');
        if starts && prev_ok {
            let a = i;
            i += 1;
            while i < s.len()
                && (s[i].is_ascii_digit()
                    || s[i] == b'.'
                    || s[i] == b'e'
                    || s[i] == b'E'
                    || ((s[i] == b'-' || s[i] == b'+') && matches!(s[i - 1], b'e' | b'E')))
            {
                i += 1;
            }
            out.push((a, i));
        } else {
            i += 1;
        }
    }
    out
}

/// A variation of a number's text: a token from [`NUMBER_TOKENS`], or the number negated,
/// scaled by a power of ten, or off by one.
fn vary_number(rng: &mut Rng, old: &str) -> String {
    let v: f64 = old.parse().unwrap_or(0.0);
    match rng.below(6) {
        0 => format!("{}", -v),
        1 => format!("{}", v * 10f64.powi(rng.range(1, 40) as i32)),
        2 => format!("{}", v + 1.0),
        3 => format!("{}", (v as i64).wrapping_sub(1)),
        _ => rng.pick(&NUMBER_TOKENS).to_string(),
    }
}

/// Replaces one number of the text.
pub fn replace_number(rng: &mut Rng, data: &[u8]) -> Option<Vec<u8>> {
    let spans = number_spans(data);
    if spans.is_empty() {
        return None;
    }
    let (a, b) = *rng.pick(&spans);
    let old = String::from_utf8_lossy(&data[a..b]).into_owned();
    let new = vary_number(rng, &old);
    let mut d = data[..a].to_vec();
    d.extend_from_slice(new.as_bytes());
    d.extend_from_slice(&data[b..]);
    Some(d)
}

/// One text-level mutation; `lines` are dictionary lines to insert (e.g. OBJ statements).
pub fn text(rng: &mut Rng, data: &[u8], others: &[Vec<u8>], lines: &[&str]) -> Vec<u8> {
    let Ok(s) = std::str::from_utf8(data) else {
        return bytes(rng, data, others);
    };
    let mut ls: Vec<String> = s.split('\n').map(str::to_string).collect();
    match rng.below(11) {
        0..=3 => {
            if let Some(d) = replace_number(rng, data) {
                return d;
            }
            return bytes(rng, data, others);
        }
        4 if !ls.is_empty() => {
            let i = rng.below(ls.len());
            ls.remove(i);
        }
        5 if !ls.is_empty() => {
            let i = rng.below(ls.len());
            let l = ls[i].clone();
            let times = if rng.one_in(8) { rng.range(2, 200) } else { 1 };
            let j = rng.below(ls.len() + 1);
            for _ in 0..times {
                ls.insert(j, l.clone());
            }
        }
        6 if ls.len() > 1 => {
            let (i, j) = (rng.below(ls.len()), rng.below(ls.len()));
            ls.swap(i, j);
        }
        7 | 8 => {
            let l = if !lines.is_empty() && !rng.one_in(4) {
                rng.pick(lines).to_string()
            } else if let Some(o) = (!others.is_empty()).then(|| rng.pick(others)) {
                let os = String::from_utf8_lossy(o);
                let ol: Vec<&str> = os.split('\n').collect();
                rng.pick(&ol).to_string()
            } else {
                String::new()
            };
            let j = rng.below(ls.len() + 1);
            ls.insert(j, l);
        }
        9 if !ls.is_empty() => {
            // Replace one word of a line.
            let i = rng.below(ls.len());
            let mut words: Vec<String> = ls[i].split(' ').map(str::to_string).collect();
            let k = rng.below(words.len());
            words[k] = if rng.one_in(2) {
                rng.pick(&NUMBER_TOKENS).to_string()
            } else {
                rng.pick(&STRING_TOKENS).to_string()
            };
            ls[i] = words.join(" ");
        }
        _ => return bytes(rng, data, others),
    }
    ls.join("\n").into_bytes()
}

// ------------------------------------------------------------------------------------------
// JSON.

fn count_nodes(v: &Value) -> usize {
    1 + match v {
        Value::Array(a) => a.iter().map(count_nodes).sum(),
        Value::Object(o) => o.values().map(count_nodes).sum(),
        _ => 0,
    }
}

fn nth_mut<'a>(v: &'a mut Value, n: &mut usize) -> Option<&'a mut Value> {
    if *n == 0 {
        return Some(v);
    }
    *n -= 1;
    match v {
        Value::Array(a) => {
            for x in a.iter_mut() {
                if let Some(r) = nth_mut(x, n) {
                    return Some(r);
                }
            }
            None
        }
        Value::Object(o) => {
            for (_, x) in o.iter_mut() {
                if let Some(r) = nth_mut(x, n) {
                    return Some(r);
                }
            }
            None
        }
        _ => None,
    }
}

fn nth(v: &Value, n: &mut usize) -> Option<Value> {
    if *n == 0 {
        return Some(v.clone());
    }
    *n -= 1;
    match v {
        Value::Array(a) => a.iter().find_map(|x| nth(x, n)),
        Value::Object(o) => o.values().find_map(|x| nth(x, n)),
        _ => None,
    }
}

/// An interesting JSON number (JSON cannot spell NaN or infinity: the text mutations do).
pub fn json_number(rng: &mut Rng) -> Value {
    match rng.below(4) {
        0 => json!(interesting_int(rng)),
        1 => json!(u64::MAX),
        _ => {
            let f = *rng.pick(&[
                0.0f64, -0.0, 1.0, -1.0, 0.5, 1e-300, 1e30, -1e30, 3.4e38, 3.5e38, -3.5e38, 1e300,
                -1e300, 1e4, 1e-45, 4e9, 2.5,
            ]);
            json!(f)
        }
    }
}

fn random_value(rng: &mut Rng, words: &[&str], depth: usize) -> Value {
    match rng.below(if depth > 2 { 4 } else { 7 }) {
        0 => Value::Null,
        1 => json!(rng.one_in(2)),
        2 => json_number(rng),
        3 => json!(if !words.is_empty() && rng.one_in(2) {
            *rng.pick(words)
        } else {
            *rng.pick(&STRING_TOKENS)
        }),
        4 => Value::Array(
            (0..rng.below(4))
                .map(|_| random_value(rng, words, depth + 1))
                .collect(),
        ),
        5 => {
            let n = *rng.pick(&[0usize, 1, 2, 3, 9, 45, 100, 1000]);
            Value::Array((0..n).map(|_| json_number(rng)).collect())
        }
        _ => {
            let mut m = Map::new();
            for _ in 0..rng.below(3) {
                let k = if !words.is_empty() {
                    rng.pick(words).to_string()
                } else {
                    "x".to_string()
                };
                m.insert(k, random_value(rng, words, depth + 1));
            }
            Value::Object(m)
        }
    }
}

/// One mutation of a JSON node.
fn mutate_node(rng: &mut Rng, node: &mut Value, words: &[&str], donor: Option<Value>) {
    match rng.below(13) {
        0 | 1 => *node = json_number(rng),
        2 => *node = random_value(rng, words, 0),
        3 => {
            if let Value::Object(o) = node {
                if !o.is_empty() {
                    let k = o
                        .keys()
                        .nth(rng.below(o.len()))
                        .cloned()
                        .unwrap_or_default();
                    o.remove(&k);
                    return;
                }
            }
            if let Value::Array(a) = node {
                if !a.is_empty() {
                    a.remove(rng.below(a.len()));
                    return;
                }
            }
            *node = Value::Null;
        }
        4 => match node {
            Value::Object(o) => {
                let k = if !words.is_empty() && rng.one_in(2) {
                    rng.pick(words).to_string()
                } else {
                    rng.pick(&STRING_TOKENS).to_string()
                };
                o.insert(k, random_value(rng, words, 0));
            }
            Value::Array(a) => {
                if let Some(x) = a.get(rng.below(a.len())).cloned() {
                    let times = *rng.pick(&[1usize, 1, 2, 10, 100]);
                    for _ in 0..times {
                        a.push(x.clone());
                    }
                } else {
                    a.push(json_number(rng));
                }
            }
            _ => *node = Value::Array(vec![node.clone()]),
        },
        5 => {
            if let Value::Array(a) = node {
                a.truncate(rng.below(a.len() + 1));
            } else {
                *node = json!({ "x": node.clone() });
            }
        }
        6 => {
            if let Value::Number(n) = node {
                let f = n.as_f64().unwrap_or(0.0);
                *node = match rng.below(6) {
                    0 => json!(-f),
                    1 => json!(f * 1e10),
                    2 => json!(f + 1.0),
                    3 => json!(f - 1.0),
                    4 => json!(f * 0.5),
                    _ => json!(f.trunc() as i64),
                };
            } else {
                *node = json_number(rng);
            }
        }
        7 => {
            if let Value::String(s) = node {
                *s = match rng.below(4) {
                    0 => String::new(),
                    1 => format!("{s}{s}"),
                    2 => s.chars().rev().collect(),
                    _ => rng.pick(&STRING_TOKENS).to_string(),
                };
            } else {
                *node = json!(*rng.pick(&STRING_TOKENS));
            }
        }
        8 => {
            if let Some(d) = donor {
                *node = d;
            }
        }
        9 => *node = Value::Null,
        10 => {
            // Deep nesting.
            let depth = *rng.pick(&[10usize, 100, 200]);
            let mut v = node.clone();
            for _ in 0..depth {
                v = Value::Array(vec![v]);
            }
            *node = v;
        }
        11 => {
            if let Value::Object(o) = node {
                // Rename a key.
                if let Some(k) = o.keys().nth(rng.below(o.len().max(1))).cloned() {
                    if let Some(v) = o.remove(&k) {
                        let nk = if !words.is_empty() {
                            rng.pick(words).to_string()
                        } else {
                            format!("{k}_")
                        };
                        o.insert(nk, v);
                    }
                }
            } else {
                *node = json!(rng.one_in(2));
            }
        }
        _ => {
            if let Value::Number(n) = node {
                *node = json!(n.to_string());
            } else {
                *node = json!([]);
            }
        }
    }
}

/// One JSON-aware mutation (falls back to text mutations on unparsable input); `words` are
/// keys and strings of the format (field names, paths).
pub fn json_mutate(rng: &mut Rng, data: &[u8], others: &[Vec<u8>], words: &[&str]) -> Vec<u8> {
    let Ok(mut v) = serde_json::from_slice::<Value>(data) else {
        return text(rng, data, others, &[]);
    };
    if rng.one_in(5) {
        // Text level: numbers become NaN, Infinity, 1e309, huge integers, ...
        return text(rng, data, others, &[]);
    }
    let donor = if !others.is_empty() && rng.one_in(3) {
        let o = rng.pick(others);
        serde_json::from_slice::<Value>(o).ok().and_then(|ov| {
            let mut k = rng.below(count_nodes(&ov));
            nth(&ov, &mut k)
        })
    } else {
        None
    };
    let mut k = rng.below(count_nodes(&v));
    if let Some(node) = nth_mut(&mut v, &mut k) {
        mutate_node(rng, node, words, donor);
    }
    let out = if rng.one_in(2) {
        serde_json::to_vec(&v)
    } else {
        serde_json::to_vec_pretty(&v)
    };
    let mut out = out.unwrap_or_default();
    if rng.one_in(8) {
        // A duplicated key, which serde_json::Value cannot hold.
        if let Some(p) = out.iter().position(|&c| c == b'{') {
            let dup = b"\"x\": 1, \"x\": 2, ";
            out.splice(p + 1..p + 1, dup.iter().copied());
        }
    }
    out
}

// ------------------------------------------------------------------------------------------
// Safetensors.

/// Splits a safetensors file into its header JSON and data; `None` when the prefix is bad.
pub fn split_safetensors(data: &[u8]) -> Option<(Value, &[u8])> {
    let n = u64::from_le_bytes(data.get(..8)?.try_into().ok()?) as usize;
    let header = data.get(8..8usize.checked_add(n)?)?;
    let v = serde_json::from_slice(header).ok()?;
    Some((v, &data[8 + n..]))
}

/// Joins a header and data into a safetensors file (header padded with spaces to 8 bytes).
pub fn join_safetensors(header: &Value, body: &[u8]) -> Vec<u8> {
    let mut h = serde_json::to_vec(header).unwrap_or_default();
    while h.len() % 8 != 0 {
        h.push(b' ');
    }
    let mut out = (h.len() as u64).to_le_bytes().to_vec();
    out.extend(h);
    out.extend_from_slice(body);
    out
}

const DTYPES: [&str; 16] = [
    "F32", "F16", "BF16", "F64", "I64", "I32", "I16", "I8", "U8", "U16", "U32", "U64", "BOOL",
    "F8_E4M3", "F8_E5M2", "X",
];

fn elem_size(dtype: &str) -> usize {
    match dtype {
        "F64" | "I64" | "U64" => 8,
        "F32" | "I32" | "U32" => 4,
        "F16" | "BF16" | "I16" | "U16" => 2,
        _ => 1,
    }
}

/// One safetensors-aware mutation; `names` are tensor names of the format (to rename to).
pub fn safetensors(rng: &mut Rng, data: &[u8], others: &[Vec<u8>], names: &[&str]) -> Vec<u8> {
    let Some((mut header, body)) = split_safetensors(data) else {
        return bytes(rng, data, others);
    };
    if !header.is_object() {
        return bytes(rng, data, others);
    }
    let body = body.to_vec();
    // Entries that are objects (`IndexMut` on a JSON value needs an object).
    let keys: Vec<String> = header
        .as_object()
        .map(|o| {
            o.iter()
                .filter(|(k, v)| *k != "__metadata__" && v.is_object())
                .map(|(k, _)| k.clone())
                .collect()
        })
        .unwrap_or_default();
    match rng.below(12) {
        0..=3 if !keys.is_empty() => {
            // A field of one tensor entry.
            let k = rng.pick(&keys).clone();
            let entry = &mut header[&k];
            match rng.below(9) {
                0 => entry["dtype"] = json!(*rng.pick(&DTYPES)),
                1 | 2 => {
                    if let Some(s) = entry["shape"].as_array_mut() {
                        if s.is_empty() || rng.one_in(4) {
                            s.push(json!(rng.range(0, 3)));
                        } else {
                            let i = rng.below(s.len());
                            s[i] = match rng.below(3) {
                                0 => json!(interesting_int(rng).unsigned_abs()),
                                1 => json!(s[i].as_u64().unwrap_or(0).wrapping_add(1)),
                                _ => json!(s[i].as_u64().unwrap_or(0).saturating_sub(1)),
                            };
                        }
                    }
                }
                3 => {
                    if let Some(s) = entry["shape"].as_array_mut() {
                        if !s.is_empty() {
                            s.remove(rng.below(s.len()));
                        }
                    }
                }
                4 | 5 => {
                    if let Some(o) = entry["data_offsets"].as_array_mut() {
                        if o.len() == 2 {
                            let i = rng.below(2);
                            let cur = o[i].as_u64().unwrap_or(0);
                            o[i] = match rng.below(3) {
                                0 => json!(interesting_int(rng).unsigned_abs()),
                                1 => json!(cur.wrapping_add(rng.range(1, 8) as u64)),
                                _ => json!(cur.saturating_sub(rng.range(1, 8) as u64)),
                            };
                        }
                    }
                }
                6 => {
                    let v = header.as_object_mut().and_then(|o| o.remove(&k));
                    let new = if !names.is_empty() {
                        rng.pick(names).to_string()
                    } else {
                        format!("{k}.x")
                    };
                    if let (Some(v), Some(o)) = (v, header.as_object_mut()) {
                        o.insert(new, v);
                    }
                }
                7 => {
                    // A second entry over the same bytes, or the tensor removed.
                    if rng.one_in(2) {
                        let v = header[&k].clone();
                        header[format!("{k}_alias")] = v;
                    } else if let Some(o) = header.as_object_mut() {
                        o.remove(&k);
                    }
                }
                _ => {
                    let mut words = names.to_vec();
                    words.extend(["dtype", "shape", "data_offsets"]);
                    let h = serde_json::to_vec(&header[&k]).unwrap_or_default();
                    let m = json_mutate(rng, &h, &[], &words);
                    header[&k] = serde_json::from_slice(&m).unwrap_or(Value::Null);
                }
            }
            join_safetensors(&header, &body)
        }
        4..=6 if !keys.is_empty() => {
            // One element of one tensor's data.
            let k = rng.pick(&keys).clone();
            let dtype = header[&k]["dtype"].as_str().unwrap_or("F32").to_string();
            let off = header[&k]["data_offsets"]
                .as_array()
                .cloned()
                .unwrap_or_default();
            let (a, b) = (
                off.first().and_then(Value::as_u64).unwrap_or(0) as usize,
                off.get(1).and_then(Value::as_u64).unwrap_or(0) as usize,
            );
            let es = elem_size(&dtype);
            let mut body = body;
            if a < b && b <= body.len() && b - a >= es {
                let n = (b - a) / es;
                let count = if rng.one_in(4) { rng.range(2, 64) } else { 1 };
                for _ in 0..count {
                    let i = a + rng.below(n) * es;
                    let bytes: Vec<u8> = match dtype.as_str() {
                        "F32" => rng.pick(&INTERESTING_F32).to_le_bytes().to_vec(),
                        "F64" => (*rng.pick(&INTERESTING_F32) as f64).to_le_bytes().to_vec(),
                        "F16" | "BF16" => rng
                            .pick(&[
                                0x7c00u16, 0xfc00, 0x7e00, 0x7bff, 0x0001, 0x8000, 0x3c00, 0x7f80,
                                0xff80, 0x7fc0,
                            ])
                            .to_le_bytes()
                            .to_vec(),
                        _ => interesting_int(rng).to_le_bytes()[..es].to_vec(),
                    };
                    body[i..i + es].copy_from_slice(&bytes);
                }
            }
            join_safetensors(&header, &body)
        }
        7 => {
            // The metadata.
            let mut m = header["__metadata__"].clone();
            if !m.is_object() || rng.one_in(6) {
                m = random_value(rng, &["side", "synthetic", "config", "format"], 0);
            } else {
                let key = *rng.pick(&["side", "synthetic", "config", "format", "x"]);
                m[key] = json!(*rng.pick(&STRING_TOKENS));
            }
            header["__metadata__"] = m;
            join_safetensors(&header, &body)
        }
        8 => {
            // The length prefix.
            let mut d = data.to_vec();
            let n = u64::from_le_bytes(d[..8].try_into().unwrap_or([0; 8]));
            let v: u64 = match rng.below(5) {
                0 => interesting_int(rng) as u64,
                1 => n.wrapping_add(rng.range(1, 16) as u64),
                2 => n.saturating_sub(rng.range(1, 16) as u64),
                3 => d.len() as u64,
                _ => (d.len() as u64).saturating_sub(8),
            };
            d[..8].copy_from_slice(&v.to_le_bytes());
            d
        }
        9 => {
            // The header JSON as a whole, keeping the data.
            let h = serde_json::to_vec(&header).unwrap_or_default();
            let mut words = names.to_vec();
            words.extend(["dtype", "shape", "data_offsets", "__metadata__"]);
            let m = json_mutate(rng, &h, &[], &words);
            let mut out = (m.len() as u64).to_le_bytes().to_vec();
            out.extend(m);
            out.extend(body);
            out
        }
        _ => bytes(rng, data, others),
    }
}

// ------------------------------------------------------------------------------------------
// PNG and JPEG.

pub const PNG_SIGNATURE: &[u8; 8] = b"\x89PNG\r\n\x1a\n";

/// CRC-32 (IEEE), as PNG chunks carry.
pub fn crc32(parts: &[&[u8]]) -> u32 {
    let mut c = 0xffff_ffffu32;
    for p in parts {
        for &b in *p {
            c ^= u32::from(b);
            for _ in 0..8 {
                c = if c & 1 != 0 {
                    0xedb8_8320 ^ (c >> 1)
                } else {
                    c >> 1
                };
            }
        }
    }
    !c
}

/// A PNG chunk: type and data.
pub type Chunk = ([u8; 4], Vec<u8>);

/// The chunks of a PNG, and any bytes after the last complete chunk.
pub fn png_chunks(data: &[u8]) -> Option<(Vec<Chunk>, Vec<u8>)> {
    let mut at = data.strip_prefix(PNG_SIGNATURE.as_slice())?;
    let mut chunks = Vec::new();
    while at.len() >= 12 {
        let n = u32::from_be_bytes(at[..4].try_into().ok()?) as usize;
        if at.len() < 12 + n {
            break;
        }
        let ty: [u8; 4] = at[4..8].try_into().ok()?;
        chunks.push((ty, at[8..8 + n].to_vec()));
        at = &at[12 + n..];
    }
    Some((chunks, at.to_vec()))
}

/// Writes chunks back, with correct CRCs unless `stale_crc`.
pub fn png_join(chunks: &[Chunk], tail: &[u8], stale_crc: bool) -> Vec<u8> {
    let mut out = PNG_SIGNATURE.to_vec();
    for (ty, d) in chunks {
        out.extend((d.len() as u32).to_be_bytes());
        out.extend(ty);
        out.extend(d);
        let crc = crc32(&[ty, d]);
        out.extend(if stale_crc { crc ^ 1 } else { crc }.to_be_bytes());
    }
    out.extend_from_slice(tail);
    out
}

const IMAGE_SIDES: [u32; 14] = [
    0,
    1,
    2,
    3,
    7,
    16384,
    16385,
    20000,
    65535,
    65536,
    1 << 24,
    0x7fff_ffff,
    0x8000_0000,
    u32::MAX,
];

/// One PNG-aware mutation (chunk CRCs recomputed), or a JPEG frame-size mutation, or bytes.
pub fn picture(rng: &mut Rng, data: &[u8], others: &[Vec<u8>]) -> Vec<u8> {
    if data.starts_with(&[0xff, 0xd8]) && !rng.one_in(3) {
        return jpeg(rng, data, others);
    }
    let Some((mut chunks, tail)) = png_chunks(data) else {
        return bytes(rng, data, others);
    };
    if rng.one_in(6) {
        return bytes(rng, data, others);
    }
    let ihdr = chunks
        .iter()
        .position(|(t, d)| t == b"IHDR" && d.len() == 13);
    match rng.below(10) {
        0..=2 if ihdr.is_some() => {
            let h = &mut chunks[ihdr.unwrap_or(0)].1;
            match rng.below(4) {
                0 => h[0..4].copy_from_slice(&rng.pick(&IMAGE_SIDES).to_be_bytes()),
                1 => h[4..8].copy_from_slice(&rng.pick(&IMAGE_SIDES).to_be_bytes()),
                2 => {
                    let s = rng.pick(&IMAGE_SIDES).to_be_bytes();
                    h[0..4].copy_from_slice(&s);
                    h[4..8].copy_from_slice(&s);
                }
                _ => {
                    let i = rng.range(8, 12);
                    h[i] = *rng.pick(&[0u8, 1, 2, 3, 4, 6, 8, 16, 255]);
                }
            }
        }
        3 if !chunks.is_empty() => {
            let i = rng.below(chunks.len());
            chunks.remove(i);
        }
        4 if !chunks.is_empty() => {
            let i = rng.below(chunks.len());
            let c = chunks[i].clone();
            chunks.insert(rng.below(chunks.len() + 1), c);
        }
        5 => {
            let ty: [u8; 4] = *rng.pick(&[
                *b"PLTE", *b"tRNS", *b"gAMA", *b"IDAT", *b"IEND", *b"zzZz", *b"acTL", *b"fcTL",
            ]);
            let n = *rng.pick(&[0usize, 1, 3, 6, 8, 26, 768, 769]);
            let d: Vec<u8> = (0..n).map(|_| rng.next_u64() as u8).collect();
            chunks.insert(rng.below(chunks.len() + 1), (ty, d));
        }
        6..=8 if !chunks.is_empty() => {
            let i = rng.below(chunks.len());
            let d = chunks[i].1.clone();
            chunks[i].1 = bytes(rng, &d, &[]);
        }
        _ if chunks.len() > 1 => {
            let (i, j) = (rng.below(chunks.len()), rng.below(chunks.len()));
            chunks.swap(i, j);
        }
        _ => return bytes(rng, data, others),
    }
    png_join(&chunks, &tail, rng.one_in(10))
}

/// Sets the frame size of a JPEG (the first SOFn marker) or mutates bytes.
fn jpeg(rng: &mut Rng, data: &[u8], others: &[Vec<u8>]) -> Vec<u8> {
    let mut d = data.to_vec();
    let sof =
        (0..d.len().saturating_sub(9)).find(|&i| d[i] == 0xff && matches!(d[i + 1], 0xc0..=0xc2));
    match sof {
        Some(i) if !rng.one_in(3) => {
            let v = *rng.pick(&[0u16, 1, 8, 16384, 16385, 20000, 65535]);
            let at = if rng.one_in(2) { i + 5 } else { i + 7 };
            d[at..at + 2].copy_from_slice(&v.to_be_bytes());
            d
        }
        _ => bytes(rng, data, others),
    }
}

// ------------------------------------------------------------------------------------------
// Archives.

/// A mutator that also sees the file's name.
pub type NamedMutator = fn(&str, &mut Rng, &[u8], &[Vec<u8>]) -> Vec<u8>;

/// One mutation of an archive: one file mutated by its kind (`by_name` picks the mutator from
/// the file name), a file dropped, or two files' contents swapped.
pub fn archive_mutate(
    rng: &mut Rng,
    data: &[u8],
    others: &[Vec<u8>],
    by_name: NamedMutator,
) -> Vec<u8> {
    let Some(mut files) = unarchive(data) else {
        return data.to_vec();
    };
    if files.is_empty() {
        return data.to_vec();
    }
    match rng.below(12) {
        0 => {
            files.remove(rng.below(files.len()));
        }
        1 if files.len() > 1 => {
            let (i, j) = (rng.below(files.len()), rng.below(files.len()));
            let (a, b) = (files[i].1.clone(), files[j].1.clone());
            files[i].1 = b;
            files[j].1 = a;
        }
        _ => {
            let i = rng.below(files.len());
            // Splice donors: the same file in the other seeds.
            let donors: Vec<Vec<u8>> = others
                .iter()
                .filter_map(|o| unarchive(o))
                .filter_map(|fs| fs.into_iter().find(|f| f.0 == files[i].0).map(|f| f.1))
                .collect();
            let name = files[i].0.clone();
            files[i].1 = by_name(&name, rng, &files[i].1, &donors);
        }
    }
    archive(&files)
}
