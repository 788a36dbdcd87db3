//! Targets: the readers of the files published EC-fit and WiLoR users hold — pickles
//! (`io::pickle`, and MANO through `hand::mano_pickle`), PLY meshes (`io::ply`), PICO contact
//! files (`fit::pico`), WiLoR's output pickle (`fit::wilor_output`) and PyTorch checkpoints
//! (`io::torch`).
//! Seeds are the committed fixtures, written by Python's pickle, trimesh and by hand.

use super::mutate;
use super::{rejected_naming, Ctx, Outcome, Rng, Target};
use hopgpu::io::pickle::{Allow, Pickle};

fn pickle_seeds() -> Vec<Vec<u8>> {
    vec![
        include_bytes!("../pickles/values_p0.pkl").to_vec(),
        include_bytes!("../pickles/values_p2.pkl").to_vec(),
        include_bytes!("../pickles/values_p4.pkl").to_vec(),
        include_bytes!("../pickles/values_p5.pkl").to_vec(),
        include_bytes!("../pickles/chumpy_scipy_py2.pkl").to_vec(),
        include_bytes!("../pickles/chumpy_scipy_p0.pkl").to_vec(),
    ]
}

/// Parse, then turn every dict value into an array where it is one (the accessors are where
/// shapes, sparse indices and nesting are trusted).
fn pickle_run(_: &mut Ctx, input: &[u8]) -> Outcome {
    match Pickle::parse("fuzz.pkl", input, &Allow::default()) {
        Ok(p) => {
            for (k, v) in p.dict(p.root).unwrap_or_default() {
                if let Err(e) = p.array(v, &k) {
                    if let Outcome::Bug(b) = rejected_naming(&e, "fuzz.pkl") {
                        return Outcome::Bug(b);
                    }
                }
            }
            Outcome::Accepted
        }
        Err(e) => rejected_naming(&e, "fuzz.pkl"),
    }
}

pub static PICKLE: Target = Target {
    name: "pickle",
    about: "pickles: io::pickle::Pickle::parse and the array accessors (numpy, chumpy, scipy)",
    seeds: pickle_seeds,
    mutate: mutate::bytes,
    run: pickle_run,
    max_len: 1 << 14,
    alloc_limit: 64 << 20,
    test_iterations: 20000,
};

fn mano_seeds() -> Vec<Vec<u8>> {
    vec![include_bytes!("../pickles/mano_like.pkl").to_vec()]
}

fn mano_run(_: &mut Ctx, input: &[u8]) -> Outcome {
    let store = match Pickle::parse("fuzz_mano.pkl", input, &Allow::default())
        .and_then(|p| hopgpu::hand::mano_pickle::from_pickle(&p))
    {
        Ok(s) => s,
        Err(e) => return rejected_naming(&e, "fuzz_mano.pkl"),
    };
    match hopgpu::hand::ManoModel::from_store(&store, "", hopgpu::hand::Side::Right) {
        Ok(_) => Outcome::Accepted,
        Err(e) => rejected_naming(&e, "fuzz_mano.pkl"),
    }
}

pub static MANO_PICKLE: Target = Target {
    name: "mano_pickle",
    about: "MANO's official pickle layout: hand::mano_pickle + ManoModel::from_store",
    seeds: mano_seeds,
    mutate: mutate::bytes,
    run: mano_run,
    max_len: 4 << 20,
    alloc_limit: 256 << 20,
    test_iterations: 300,
};

fn ply_seeds() -> Vec<Vec<u8>> {
    vec![
        include_bytes!("../meshes/sphere_binary.ply").to_vec(),
        include_bytes!("../meshes/sphere_ascii.ply").to_vec(),
        include_bytes!("../meshes/quads_big_endian.ply").to_vec(),
    ]
}

const PLY_LINES: [&str; 6] = [
    "element vertex 4294967295",
    "element face 99999999",
    "property list uint uint vertex_indices",
    "property double x",
    "format binary_big_endian 1.0",
    "end_header",
];

fn ply_mutate(rng: &mut Rng, data: &[u8], others: &[Vec<u8>]) -> Vec<u8> {
    if rng.one_in(2) {
        mutate::text(rng, data, others, &PLY_LINES)
    } else {
        mutate::bytes(rng, data, others)
    }
}

fn ply_run(_: &mut Ctx, input: &[u8]) -> Outcome {
    match hopgpu::io::ply::parse("fuzz.ply", input) {
        Ok(m) => {
            let nv = m.vertices.len() as u32;
            if m.faces.iter().flatten().any(|&i| i >= nv) {
                return Outcome::Bug("a face refers past the vertices".into());
            }
            if m.vertices.iter().flatten().any(|x| !x.is_finite()) {
                return Outcome::Bug("a non-finite vertex was accepted".into());
            }
            Outcome::Accepted
        }
        Err(e) => rejected_naming(&e, "fuzz.ply"),
    }
}

pub static PLY: Target = Target {
    name: "ply",
    about: "PLY meshes: io::ply::parse (ASCII, binary, both byte orders)",
    seeds: ply_seeds,
    mutate: ply_mutate,
    run: ply_run,
    max_len: 1 << 14,
    alloc_limit: 64 << 20,
    test_iterations: 20000,
};

fn pico_seeds() -> Vec<Vec<u8>> {
    vec![br#"{"data": [
        {"name": "humanShapeThumb", "contactPoints": ["v 10", "v 11"]},
        {"name": "humanShapePalm", "contactPoints": ["v 3000"]},
        {"name": "objShapeThumb", "contactPoints": ["f 0 0.2 0.3 0.5", "v 3"]},
        {"name": "objShapePalm", "contactPoints": ["f 1 1 0 0"]},
        {"name": "objShapeLonely", "contactPoints": []}
    ]}"#
    .to_vec()]
}

const PICO_WORDS: [&str; 8] = [
    "humanShapeThumb",
    "objShapeThumb",
    "humanShape",
    "objShape",
    "v 3106",
    "f 1 0.5 0.5 0",
    "e 0 1 0.5",
    "contactPoints",
];

fn pico_mutate(rng: &mut Rng, data: &[u8], others: &[Vec<u8>]) -> Vec<u8> {
    mutate::json_mutate(rng, data, others, &PICO_WORDS)
}

fn pico_run(_: &mut Ctx, input: &[u8]) -> Outcome {
    let Ok(text) = std::str::from_utf8(input) else {
        return Outcome::Rejected("not UTF-8".into());
    };
    let faces = [[0u32, 1, 2], [0, 2, 3]];
    match hopgpu::fit::pico::parse("fuzz.json", text, &faces, 4) {
        Ok(c) => {
            let bad = c.contacts.iter().any(|c| {
                c.hand_vertex >= 3106 || c.face >= 2 || !c.bary.iter().all(|b| b.is_finite())
            });
            if bad {
                Outcome::Bug("an out-of-range contact was accepted".into())
            } else {
                Outcome::Accepted
            }
        }
        Err(e) => rejected_naming(&e, "fuzz.json"),
    }
}

pub static PICO: Target = Target {
    name: "pico",
    about: "PICO contact files: fit::pico::parse",
    seeds: pico_seeds,
    mutate: pico_mutate,
    run: pico_run,
    max_len: 1 << 14,
    alloc_limit: 64 << 20,
    test_iterations: 20000,
};

fn wilor_seeds() -> Vec<Vec<u8>> {
    vec![include_bytes!("../pickles/wilor_output.pkl").to_vec()]
}

fn wilor_run(_: &mut Ctx, input: &[u8]) -> Outcome {
    let p = match Pickle::parse("fuzz_wilor.pkl", input, &Allow::default()) {
        Ok(p) => p,
        Err(e) => return rejected_naming(&e, "fuzz_wilor.pkl"),
    };
    match hopgpu::fit::wilor_output::WilorOutput::from_pickle(&p) {
        Ok(w) => {
            for side in [hopgpu::hand::Side::Right, hopgpu::hand::Side::Left] {
                if let Some(h) = w.side(side) {
                    let m = h.mano_params(side);
                    if !m
                        .global_orient
                        .iter()
                        .chain(&m.transl)
                        .all(|x| x.is_finite())
                    {
                        return Outcome::Bug("non-finite MANO parameters accepted".into());
                    }
                }
            }
            Outcome::Accepted
        }
        Err(e) => rejected_naming(&e, "fuzz_wilor.pkl"),
    }
}

pub static WILOR_OUTPUT: Target = Target {
    name: "wilor_output",
    about: "wilor_output.pkl: fit::wilor_output::WilorOutput and its MANO parameters",
    seeds: wilor_seeds,
    mutate: mutate::bytes,
    run: wilor_run,
    max_len: 1 << 16,
    alloc_limit: 64 << 20,
    test_iterations: 3000,
};

// ------------------------------------------------------------------------------------------
// PyTorch checkpoints (`io::torch`): the zip layout (its pickle mutated with the CRCs mended,
// so that the mutations reach the pickle and the tensor rebuilding, not only the CRC check)
// and the legacy layout (no CRC), from the committed `torch/` fixtures written by torch.save.

fn torch_seeds() -> Vec<Vec<u8>> {
    vec![
        include_bytes!("../torch/plain.pt").to_vec(),
        include_bytes!("../torch/shared.pt").to_vec(),
        include_bytes!("../torch/lightning.ckpt").to_vec(),
        include_bytes!("../torch/wilor_style.ckpt").to_vec(),
        include_bytes!("../torch/legacy.pt").to_vec(),
    ]
}

fn u16_at(b: &[u8], i: usize) -> Option<usize> {
    Some(u16::from_le_bytes(b.get(i..i + 2)?.try_into().ok()?) as usize)
}

fn u32_at(b: &[u8], i: usize) -> Option<usize> {
    Some(u32::from_le_bytes(b.get(i..i + 4)?.try_into().ok()?) as usize)
}

/// Mutates bytes of the stored `…/data.pkl` in place and writes its new CRC-32 into the local
/// header and the central directory entry; `None` when the archive is not laid out so.
fn torch_pickle_mutate(rng: &mut Rng, data: &[u8]) -> Option<Vec<u8>> {
    let mut out = data.to_vec();
    let ends_pkl = |name: &[u8]| name.ends_with(b"data.pkl");
    let local = (0..out.len().saturating_sub(30)).find(|&i| {
        out[i..].starts_with(b"PK\x03\x04")
            && u16_at(&out, i + 26)
                .and_then(|n| out.get(i + 30..i + 30 + n))
                .is_some_and(ends_pkl)
    })?;
    let (n, e) = (u16_at(&out, local + 26)?, u16_at(&out, local + 28)?);
    let size = u32_at(&out, local + 18)?;
    let start = local + 30 + n + e;
    if size == 0 || start + size > out.len() {
        return None;
    }
    for _ in 0..1 + rng.below(4) {
        let at = start + rng.below(size);
        out[at] = match rng.below(3) {
            0 => rng.below(256) as u8,
            1 => out[at] ^ (1 << rng.below(8)),
            _ => [0u8, 0xff, 0x7f, 0x80, b'q', b'h', b'X', b'J'][rng.below(8)],
        };
    }
    let crc = mutate::crc32(&[&out[start..start + size]]).to_le_bytes();
    out[local + 14..local + 18].copy_from_slice(&crc);
    let central = (0..out.len().saturating_sub(46)).find(|&i| {
        out[i..].starts_with(b"PK\x01\x02")
            && u16_at(&out, i + 28)
                .and_then(|n| out.get(i + 46..i + 46 + n))
                .is_some_and(ends_pkl)
    })?;
    out[central + 16..central + 20].copy_from_slice(&crc);
    Some(out)
}

fn torch_mutate(rng: &mut Rng, data: &[u8], others: &[Vec<u8>]) -> Vec<u8> {
    if data.starts_with(b"PK") && !rng.one_in(4) {
        if let Some(m) = torch_pickle_mutate(rng, data) {
            return m;
        }
    }
    mutate::bytes(rng, data, others)
}

fn torch_run(_: &mut Ctx, input: &[u8]) -> Outcome {
    match hopgpu::io::torch::from_bytes("fuzz.ckpt", input) {
        Ok(ck) => {
            for (name, t) in &ck.tensors {
                if t.data.len() != t.numel() * t.dtype.size() {
                    return Outcome::Bug(format!(
                        "tensor `{name}`: {} bytes for shape {:?} of {}",
                        t.data.len(),
                        t.shape,
                        t.dtype.name()
                    ));
                }
            }
            Outcome::Accepted
        }
        Err(e) => rejected_naming(&e, "fuzz.ckpt"),
    }
}

pub static TORCH_CHECKPOINT: Target = Target {
    name: "torch_checkpoint",
    about: "PyTorch checkpoints: io::torch::from_bytes (zip with CRC-mended pickle mutations, legacy layout)",
    seeds: torch_seeds,
    mutate: torch_mutate,
    run: torch_run,
    max_len: 1 << 16,
    alloc_limit: 256 << 20,
    test_iterations: 20000,
};
