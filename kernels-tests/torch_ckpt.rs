//! PyTorch checkpoints (kernels-tests/torch/, written by make_fixtures.py there with torch)
//! read by `hopgpu::io::torch`, each against its safetensors twin bit for bit; broken files
//! fail with errors that name the file and the tensor.

use std::path::PathBuf;

use hopgpu::io::torch::{self, TorchDtype};
use hopgpu::nn::WeightStore;

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("kernels-tests/torch")
        .join(name)
}

fn dtype_of(d: safetensors::Dtype) -> TorchDtype {
    use safetensors::Dtype as D;
    match d {
        D::F32 => TorchDtype::F32,
        D::F16 => TorchDtype::F16,
        D::BF16 => TorchDtype::BF16,
        D::F64 => TorchDtype::F64,
        D::I64 => TorchDtype::I64,
        D::I32 => TorchDtype::I32,
        D::I16 => TorchDtype::I16,
        D::I8 => TorchDtype::I8,
        D::U8 => TorchDtype::U8,
        D::BOOL => TorchDtype::Bool,
        other => panic!("twin dtype {other:?}"),
    }
}

/// Loads `ckpt` and checks that its tensors are exactly the twin's: names, dtypes, shapes, bytes.
fn check_against_twin(ckpt: &str, twin: &str) -> torch::TorchCheckpoint {
    let ck = torch::load(fixture(ckpt)).unwrap_or_else(|e| panic!("{ckpt}: {e}"));
    let bytes = std::fs::read(fixture(twin)).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let mut want: Vec<String> = st.names().into_iter().map(String::from).collect();
    want.sort();
    let got: Vec<String> = ck.tensors.keys().cloned().collect();
    assert_eq!(got, want, "{ckpt}: tensor names");
    for name in &want {
        let v = st.tensor(name).unwrap();
        let t = &ck.tensors[name];
        assert_eq!(t.dtype, dtype_of(v.dtype()), "{ckpt}: `{name}` dtype");
        assert_eq!(t.shape, v.shape(), "{ckpt}: `{name}` shape");
        assert_eq!(t.data, v.data(), "{ckpt}: `{name}` bytes");
        assert_eq!(
            t.data.len(),
            t.numel() * t.dtype.size(),
            "{ckpt}: `{name}` length"
        );
    }
    ck
}

/// The checkpoint's weight store equals the twin's `WeightStore::open`, tensor for tensor.
fn check_weight_store(ck: torch::TorchCheckpoint, twin: &str) {
    let a = ck.into_weight_store().unwrap();
    let b = WeightStore::open(fixture(twin)).unwrap();
    assert_eq!(a.names(), b.names());
    for n in b.names() {
        let (x, y) = (a.get(n).unwrap(), b.get(n).unwrap());
        assert_eq!(
            (x.dtype, &x.shape, &x.bytes),
            (y.dtype, &y.shape, &y.bytes),
            "`{n}`"
        );
    }
}

#[test]
fn torch_state_dict_matches_safetensors_bit_for_bit() {
    let ck = check_against_twin("plain.pt", "plain.safetensors");
    assert!(ck.tensors.contains_key("0.weight") && ck.tensors.contains_key("1.bias"));
    assert!(ck.skipped.is_empty(), "{:?}", ck.skipped);
    check_weight_store(ck, "plain.safetensors");
    // open_weights tells the formats apart and gives the same store.
    let a = torch::open_weights(fixture("plain.pt")).unwrap();
    let b = torch::open_weights(fixture("plain.safetensors")).unwrap();
    assert_eq!(a.names(), b.names());
    for n in b.names() {
        assert_eq!(a.get(n).unwrap().bytes, b.get(n).unwrap().bytes, "`{n}`");
    }
    assert!(a.source().ends_with("plain.pt"));
}

#[test]
fn torch_every_dtype_scalars_empties_and_parameters() {
    let mut ck = check_against_twin("dtypes.pt", "dtypes.safetensors");
    assert_eq!(ck.tensors["scalar"].shape, Vec::<usize>::new());
    assert_eq!(ck.tensors["empty"].shape, [0, 4]);
    assert_eq!(ck.tensors["param"].dtype, TorchDtype::F16);
    // Non-float tensors are refused by the weight store, each by name, until dropped.
    let e = ck.clone().into_weight_store().unwrap_err().to_string();
    for n in ["f64", "i64", "i32", "i16", "i8", "u8", "bool"] {
        assert!(e.contains(&format!("`{n}`")), "{n}: {e}");
    }
    assert!(e.contains("dtypes.pt") && !e.contains("`f16`"), "{e}");
    let mut dropped = ck.retain_floats();
    dropped.sort();
    assert_eq!(dropped, ["bool", "f64", "i16", "i32", "i64", "i8", "u8"]);
    let store = ck.into_weight_store().unwrap();
    assert_eq!(
        store.names(),
        ["bf16", "empty", "f16", "f32", "param", "scalar"]
    );
}

#[test]
fn torch_views_of_one_storage_and_strided_views() {
    let ck = check_against_twin("shared.pt", "shared.safetensors");
    assert_eq!(ck.tensors["transposed"].shape, [6, 4]);
    assert_eq!(ck.tensors["every_other_column"].shape, [4, 3]);
    assert_eq!(ck.tensors["tied"], ck.tensors["base"]);
    // The same views from a big-endian archive come out little-endian, identical.
    check_against_twin("big_endian.pt", "shared.safetensors");
    // And from an archive whose sizes and offsets are all in zip64 records.
    check_against_twin("zip64.pt", "shared.safetensors");
}

#[test]
fn torch_lightning_checkpoint_gives_its_state_dict() {
    let ck = check_against_twin("lightning.ckpt", "lightning.safetensors");
    assert!(ck.tensors.contains_key("model.0.weight"));
    assert!(ck.tensors.contains_key("model.1.num_batches_tracked"));
    assert_eq!(ck.info["epoch"], "3");
    assert_eq!(ck.info["global_step"], "120");
    assert_eq!(ck.info["pytorch-lightning_version"], "2.1.0");
    // The argparse.Namespace is never run: its fields are read as data.
    assert_eq!(ck.info["hyper_parameters.args.name"], "hop");
    assert_eq!(ck.info["hyper_parameters.args.layers"], "2");
    assert_eq!(ck.info["hyper_parameters.lr"], "0.001");
    let mut ck = ck;
    assert_eq!(ck.retain_floats(), ["model.1.num_batches_tracked"]);
    let store = ck.into_weight_store().unwrap();
    assert_eq!(store.metadata("epoch"), Some("3"));
}

#[test]
fn torch_wilor_style_checkpoint_with_a_yacs_cfgnode() {
    let ck = check_against_twin("wilor_style.ckpt", "wilor_style.safetensors");
    assert_eq!(ck.info["epoch"], "1");
    assert_eq!(ck.info["hyper_parameters.cfg.MODEL.IMAGE_SIZE"], "256");
    assert_eq!(ck.info["hyper_parameters.cfg.MODEL.BACKBONE.TYPE"], "vit");
    check_weight_store(ck, "wilor_style.safetensors");
}

#[test]
fn torch_nested_dicts_and_lists_flatten_with_dots() {
    let ck = check_against_twin("nested.pth", "nested.safetensors");
    assert_eq!(ck.info["ema.decay"], "0.999");
    assert_eq!(ck.info["iteration"], "5");
}

#[test]
fn torch_legacy_layout() {
    check_against_twin("legacy.pt", "legacy.safetensors");
}

fn err(name: &str) -> String {
    torch::load(fixture(name)).unwrap_err().to_string()
}

#[test]
fn torch_broken_checkpoints_name_file_and_tensor() {
    check_against_twin("stride_src.pt", "stride_src.safetensors");
    let e = err("bad_stride.pt");
    assert!(
        e.contains("bad_stride.pt") && e.contains("`bad`") && e.contains("past the end"),
        "{e}"
    );
    let e = err("bad_offset.pt");
    assert!(
        e.contains("bad_offset.pt")
            && e.contains("`bad`")
            && e.contains("offset 5")
            && e.contains("past the end"),
        "{e}"
    );
    let e = err("bad_numel.pt");
    assert!(
        e.contains("bad_numel.pt") && e.contains("`bad`") && e.contains("says 9 float32"),
        "{e}"
    );
    let e = err("missing_storage.pt");
    assert!(
        e.contains("missing_storage.pt") && e.contains("`bad`") && e.contains("data/1"),
        "{e}"
    );
    let e = err("compressed.pt");
    assert!(
        e.contains("compressed.pt") && e.contains("compressed") && e.contains("torch.save"),
        "{e}"
    );
    let e = err("unknown_rebuilder.pt");
    assert!(
        e.contains("unknown_rebuilder.pt")
            && e.contains("`ok`")
            && e.contains("_rebuild_tensor_v9"),
        "{e}"
    );
    let e = err("plain.safetensors");
    assert!(e.contains("not a torch checkpoint"), "{e}");
}

/// Rewrites `name` with `edit` into a temporary file and loads it.
fn load_edited(
    name: &str,
    edit: impl FnOnce(&mut Vec<u8>),
) -> Result<torch::TorchCheckpoint, String> {
    let mut bytes = std::fs::read(fixture(name)).unwrap();
    edit(&mut bytes);
    torch::from_bytes(name, &bytes).map_err(|e| e.to_string())
}

#[test]
fn torch_truncated_and_corrupted_files_fail_cleanly() {
    for name in [
        "lightning.ckpt",
        "shared.pt",
        "legacy.pt",
        "dtypes.pt",
        "zip64.pt",
    ] {
        let len = std::fs::read(fixture(name)).unwrap().len();
        for cut in (0..len).step_by(997).chain([len - 1, len - 22]) {
            let r = load_edited(name, |b| b.truncate(cut));
            let e = r
                .err()
                .unwrap_or_else(|| panic!("{name} cut at {cut} loaded"));
            assert!(e.contains(name), "{name} cut at {cut}: {e}");
        }
    }
    // A flipped byte inside a storage is caught by the CRC, naming the entry.
    let bytes = std::fs::read(fixture("plain.pt")).unwrap();
    let ck = torch::load(fixture("plain.pt")).unwrap();
    let weight = &ck.tensors["0.weight"].data[..8];
    let at = bytes.windows(8).position(|w| w == weight).unwrap() + 3;
    let e = load_edited("plain.pt", |b| b[at] ^= 0x55).unwrap_err();
    assert!(e.contains("plain.pt") && e.contains("CRC"), "{e}");
    // Every single-byte change anywhere gives a checkpoint or an error, never a panic.
    for at in (0..bytes.len()).step_by(7) {
        let _ = load_edited("plain.pt", |b| b[at] = b[at].wrapping_add(0x41));
    }
    for name in ["legacy.pt", "wilor_style.ckpt"] {
        let len = std::fs::read(fixture(name)).unwrap().len();
        for at in 0..len {
            let _ = load_edited(name, |b| b[at] ^= 0xff);
        }
    }
    // Inside data.pkl the CRC would catch every change first: edit the pickle and fix its
    // CRC, so that the pickle reader and the dict-subclass fallback see every mutation.
    let bytes = std::fs::read(fixture("wilor_style.ckpt")).unwrap();
    let u16_at = |b: &[u8], i: usize| u16::from_le_bytes([b[i], b[i + 1]]) as usize;
    let u32_at = |b: &[u8], i: usize| u32::from_le_bytes(b[i..i + 4].try_into().unwrap()) as usize;
    let central = (0..bytes.len() - 46)
        .find(|&i| {
            bytes[i..i + 4] == *b"PK\x01\x02"
                && bytes[i + 46..i + 46 + u16_at(&bytes, i + 28)].ends_with(b"/data.pkl")
        })
        .unwrap();
    let local = u32_at(&bytes, central + 42);
    let start = local + 30 + u16_at(&bytes, local + 26) + u16_at(&bytes, local + 28);
    let end = start + u32_at(&bytes, central + 24);
    assert_eq!(bytes[start], 0x80, "data.pkl found");
    let crc = |d: &[u8]| {
        let mut c = !0u32;
        for &x in d {
            c ^= x as u32;
            for _ in 0..8 {
                c = if c & 1 != 0 {
                    0xedb8_8320 ^ (c >> 1)
                } else {
                    c >> 1
                };
            }
        }
        !c
    };
    let mut loaded = 0;
    for at in start..end {
        for delta in [1u8, 0x80] {
            let mut b = bytes.clone();
            b[at] = b[at].wrapping_add(delta);
            let c = crc(&b[start..end]);
            b[central + 16..central + 20].copy_from_slice(&c.to_le_bytes());
            match torch::from_bytes("wilor_style.ckpt", &b) {
                Ok(_) => loaded += 1,
                Err(e) => assert!(e.to_string().contains("wilor_style.ckpt"), "{e}"),
            }
        }
    }
    // Some edits (a digit of a number, a letter of a string) leave a valid checkpoint.
    assert!(loaded > 0 && loaded < 2 * (end - start), "{loaded}");
}
