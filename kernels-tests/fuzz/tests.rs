//! Bounded fuzz runs (`cargo test --release fuzz`), the committed regression inputs, and the
//! engine's own checks.

use std::time::Duration;

use super::*;

/// The base seed of the bounded runs (a long run picks its own with `--seed`).
const TEST_SEED: u64 = 0x600D_5EED;

fn bounded(name: &str) {
    let t = target(name).expect("a target of that name");
    for (i, s) in (t.seeds)().iter().enumerate() {
        match run_input(t, s, Duration::from_secs(20)) {
            Ok(Outcome::Accepted | Outcome::Known(_)) => {}
            other => panic!("{name}: seed {i} is not accepted: {other:?}"),
        }
    }
    let budget = Budget {
        iterations: Some(t.test_iterations),
        seconds: None,
        case_timeout: Duration::from_secs(10),
        seeds_first: false,
    };
    let stats = run(t, TEST_SEED, &budget, Duration::from_secs(3600), |_| {});
    println!(
        "fuzz {name}: {} cases in {:.1} s ({} accepted, {} rejected), slowest {:.1} ms (seed {:#x}), known {:?}",
        stats.iterations,
        stats.elapsed.as_secs_f64(),
        stats.accepted,
        stats.rejected,
        stats.slowest.0.as_secs_f64() * 1e3,
        stats.slowest.1,
        stats.known
    );
    let report: Vec<String> = stats.findings.iter().map(|f| f.to_string()).collect();
    assert!(
        stats.findings.is_empty(),
        "{} finding(s):\n{}",
        stats.findings.len(),
        report.join("\n")
    );
    assert!(
        stats.accepted > 0 && stats.rejected > 0,
        "{name}: mutations should sometimes pass and sometimes fail ({} accepted, {} rejected)",
        stats.accepted,
        stats.rejected
    );
}

#[test]
fn fuzz_weights() {
    bounded("weights");
}

#[test]
fn fuzz_mano() {
    bounded("mano");
}

#[test]
fn fuzz_hopformer_config() {
    bounded("hopformer_config");
}

#[test]
fn fuzz_obj_text() {
    bounded("obj_text");
}

#[test]
fn fuzz_obj_load() {
    bounded("obj_load");
}

#[test]
fn fuzz_degrees_of_scale() {
    bounded("degrees_of_scale");
}

#[test]
fn fuzz_image() {
    bounded("image");
}

#[test]
fn fuzz_mask() {
    bounded("mask");
}

#[test]
fn fuzz_bbox() {
    bounded("bbox");
}

#[test]
fn fuzz_sample() {
    bounded("sample");
}

#[test]
fn fuzz_fit_config() {
    bounded("fit_config");
}

#[test]
fn fuzz_eval_prediction() {
    bounded("eval_prediction");
}

#[test]
fn fuzz_eval_ground_truth() {
    bounded("eval_ground_truth");
}

#[test]
fn fuzz_eval_pair() {
    bounded("eval_pair");
}

#[test]
fn fuzz_pickle() {
    bounded("pickle");
}

#[test]
fn fuzz_mano_pickle() {
    bounded("mano_pickle");
}

#[test]
fn fuzz_ply() {
    bounded("ply");
}

#[test]
fn fuzz_pico() {
    bounded("pico");
}

#[test]
fn fuzz_wilor_output() {
    bounded("wilor_output");
}

#[test]
fn fuzz_torch_checkpoint() {
    bounded("torch_checkpoint");
}

#[test]
fn fuzz_ecfit_folder() {
    bounded("ecfit_folder");
}

#[test]
fn fuzz_every_target_has_a_test() {
    let src = include_str!("tests.rs");
    for t in targets() {
        assert!(
            src.contains(&format!("bounded(\"{}\")", t.name)),
            "no bounded test for `{}`",
            t.name
        );
    }
}

#[test]
fn fuzz_regressions_stay_fixed() {
    let all = regressions();
    assert!(!all.is_empty(), "no regression inputs found");
    for (name, t, bytes) in all {
        match run_input(t, &bytes, Duration::from_secs(20)) {
            Ok(_) => {}
            Err(f) => panic!("regression {name}: {f}"),
        }
    }
}

// ------------------------------------------------------------------------------------------
// Named regressions: each finding of the fuzzer, with the outcome its fix gives.

/// The outcome of one input (a finding fails the test).
fn outcome(t: &'static Target, input: &[u8]) -> Outcome {
    match run_input(t, input, Duration::from_secs(20)) {
        Ok(o) => o,
        Err(f) => panic!("{f}"),
    }
}

fn rejected_with(t: &'static Target, input: &[u8], wants: &[&str]) {
    match outcome(t, input) {
        Outcome::Rejected(msg) => {
            for w in wants {
                assert!(msg.contains(w), "`{w}` missing from: {msg}");
            }
        }
        other => panic!("expected a rejection naming {wants:?}, got {other:?}"),
    }
}

fn regression(name: &str) -> Vec<u8> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("kernels-tests/fuzz/regressions")
        .join(name);
    std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// Writes `value` over element `index` of the F32 tensor `name` of a safetensors file.
fn poke_f32(file: &[u8], name: &str, index: usize, value: f32) -> Vec<u8> {
    let (header, body) = mutate::split_safetensors(file).expect("a safetensors file");
    let start = header[name]["data_offsets"][0].as_u64().expect("offsets") as usize;
    let mut body = body.to_vec();
    body[start + 4 * index..start + 4 * index + 4].copy_from_slice(&value.to_le_bytes());
    mutate::join_safetensors(&header, &body)
}

/// The files of a seed archive, with `f` applied.
fn edit_archive(seed: &[u8], f: impl FnOnce(&mut Vec<(String, Vec<u8>)>)) -> Vec<u8> {
    let mut files = unarchive(seed).expect("an archive");
    f(&mut files);
    archive(&files)
}

fn file_mut<'a>(files: &'a mut [(String, Vec<u8>)], name: &str) -> &'a mut Vec<u8> {
    &mut files
        .iter_mut()
        .find(|f| f.0 == name)
        .unwrap_or_else(|| panic!("no {name}"))
        .1
}

#[test]
fn regression_mano_integer_errors_name_the_file() {
    // Found by `mano`: `f[581][0] holds 1e-45, not an integer` named no file.
    let seed = &(weights::MANO.seeds)()[0];
    let bad = poke_f32(seed, "f", 581 * 3, 1e-45);
    rejected_with(
        &weights::MANO,
        &bad,
        &["fuzz-mano.safetensors", "`f[581][0]`", "not an integer"],
    );
    let bad = poke_f32(seed, "kintree_table", 3, 0.5);
    rejected_with(
        &weights::MANO,
        &bad,
        &["fuzz-mano.safetensors", "kintree_table[0][3]"],
    );
}

#[test]
fn regression_obj_mtllib_dev_zero_is_never_read() {
    // Found by `obj_load` (an 8 GB allocation, then an abort) and by `sample` (a hang): tobj
    // opened the material file an OBJ names.
    let start = std::time::Instant::now();
    assert_eq!(
        outcome(
            &object::OBJ_LOAD,
            &regression("obj_load--mtllib-dev-zero.obj")
        ),
        Outcome::Accepted
    );
    let seed = &(sample::SAMPLE.seeds)()[0];
    let with_mtllib = edit_archive(seed, |files| {
        let obj = file_mut(files, "object.obj");
        let mut text = b"mtllib /dev/zero\nusemtl x\n".to_vec();
        text.extend_from_slice(obj);
        *obj = text;
    });
    assert_eq!(outcome(&sample::SAMPLE, &with_mtllib), Outcome::Accepted);
    assert!(start.elapsed() < Duration::from_secs(10));
}

#[test]
fn regression_sample_files_that_are_devices_are_refused() {
    // A sample.json naming /dev/zero or /dev/stdin as a file would read forever.
    let seed = &(sample::SAMPLE.seeds)()[0];
    for (field, path) in [
        ("image", "/dev/zero"),
        ("hand", "/dev/stdin"),
        ("object", "/dev/zero"),
        ("template", "/dev/zero"),
    ] {
        let bad = edit_archive(seed, |files| {
            let j = file_mut(files, "sample.json");
            let mut v: serde_json::Value = serde_json::from_slice(j).expect("JSON");
            match field {
                "image" => v["image"] = path.into(),
                "hand" => v["masks"]["hand"] = path.into(),
                "object" => v["masks"]["object"] = path.into(),
                _ => v["object"]["template"] = path.into(),
            }
            *j = serde_json::to_vec(&v).expect("JSON");
        });
        rejected_with(&sample::SAMPLE, &bad, &[path, "not a regular file"]);
    }
}

#[test]
fn regression_bbox_with_a_huge_edge_is_refused() {
    // Found by `bbox`: (10, 20.5, 31, 3.4e38) passed validate and gave an infinite crop.
    match outcome(&image::BBOX, &regression("bbox--huge-edge.txt")) {
        Outcome::Rejected(m) => assert!(m.contains("16777216"), "{m}"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn regression_fit_config_names_the_file_and_refuses_infinite_weights() {
    // Found by `fit_config`: a weight of 1e39 (inf as f32) was accepted, and validation
    // errors named no file.
    rejected_with(
        &sample::FIT_CONFIG,
        &regression("fit_config--infinite-weight.json"),
        &["fuzz-fit.json", "weights.contact", "inf"],
    );
    rejected_with(
        &sample::FIT_CONFIG,
        &regression("fit_config--validate-error-names-the-file.json"),
        &["fuzz-fit.json", "render_size"],
    );
}

#[test]
fn regression_obj_implausible_coordinates_name_the_line() {
    rejected_with(
        &object::OBJ_LOAD,
        &regression("obj_load--huge-coordinate.obj"),
        &["fuzz.obj", "line 2", "implausible"],
    );
    rejected_with(
        &object::OBJ_TEXT,
        &regression("obj_text--tiny-weight.obj"),
        &["fuzz.obj", "line 2", "implausible"],
    );
}

#[test]
fn regression_eval_nan_in_a_valid_frame_is_an_error() {
    // Found by `eval_pair`: NaN (or inf) in frames that enter the metrics dropped out of the
    // NaN-means; an all-NaN right hand improved CDev.
    let seed = &(eval::EVAL_PAIR.seeds)()[0];
    let bad = edit_archive(seed, |files| {
        let p = file_mut(files, "pred.safetensors");
        *p = poke_f32(p, "mano.v3d.cam.r", 4 * 3 + 1, f32::NAN);
    });
    rejected_with(
        &eval::EVAL_PAIR,
        &bad,
        &[
            "pred.safetensors",
            "mano.v3d.cam.r",
            "frame 0, point 4",
            "NaN",
        ],
    );
    let bad = edit_archive(seed, |files| {
        let g = file_mut(files, "gt.safetensors");
        *g = poke_f32(g, "object.v.cam", 8 * 3 * 5 + 2, f32::INFINITY);
    });
    rejected_with(
        &eval::EVAL_PAIR,
        &bad,
        &["gt.safetensors", "object.v.cam", "frame 5"],
    );
    // Frame 3 is not valid (is_valid = 0): anything goes there.
    let fine = edit_archive(seed, |files| {
        let p = file_mut(files, "pred.safetensors");
        *p = poke_f32(p, "object.v.cam", 8 * 3 * 3, f32::NAN);
    });
    assert_eq!(outcome(&eval::EVAL_PAIR, &fine), Outcome::Accepted);
}

#[test]
fn regression_a_tiny_jpeg_claiming_16384_squared_is_refused_at_once() {
    // Found by `image` and `mask` as hangs: 685 bytes decoded into 16384² for over 5 s.
    let input = regression("image--tiny-jpeg-claims-16384x16384.jpg");
    for t in [&image::IMAGE, &image::MASK] {
        let start = std::time::Instant::now();
        rejected_with(t, &input, &["16384×16384", "cannot fit in 685 bytes"]);
        assert!(start.elapsed() < Duration::from_secs(2), "{}", t.name);
    }
}

#[test]
fn regression_degrees_of_scale_tiny_values_and_extreme_glasses() {
    // Found by `degrees_of_scale`: 1e-45 m scaled a plate to nothing; a 15:1 glass measured
    // 18 % off its target (the target checks every accepted case within 1 %).
    rejected_with(
        &object::DEGREES_OF_SCALE,
        &regression("degrees_of_scale--denormal-diameter.txt"),
        &["`diameter`", "under 0.001 m"],
    );
    assert_eq!(
        outcome(
            &object::DEGREES_OF_SCALE,
            &regression("degrees_of_scale--glass-15-to-1.txt")
        ),
        Outcome::Accepted
    );
}

// ------------------------------------------------------------------------------------------
// The engine itself.

#[test]
fn fuzz_engine_cases_are_reproducible() {
    let t = &weights::WEIGHTS;
    let seeds = (t.seeds)();
    for i in 0..50 {
        let s = case_seed(7, i);
        assert_eq!(case_input(t, &seeds, s), case_input(t, &seeds, s));
    }
    assert_ne!(case_seed(7, 1), case_seed(7, 2));
    assert_ne!(case_seed(7, 1), case_seed(8, 1));
    let files = vec![
        ("a.json".to_string(), b"{}".to_vec()),
        ("b".to_string(), vec![0, 1, 2]),
    ];
    assert_eq!(unarchive(&archive(&files)), Some(files));
    assert_eq!(unarchive(b"HFZA\x00\x00\x00\x00"), Some(vec![]));
    assert_eq!(unarchive(b"HFZA\x05\x00\x00\x00"), None);
    assert_eq!(unarchive(b"nope"), None);
    assert_eq!(mutate::crc32(&[b"123456789"]), 0xCBF4_3926);
    assert_eq!(
        mutate::number_spans(b"v 1.5 -2e-3 x3 .5"),
        vec![(2, 5), (6, 11), (15, 17)]
    );
    assert_eq!(safe_name("../x/y"), "_.._x_y");
}

fn bad_run(_: &mut Ctx, input: &[u8]) -> Outcome {
    let s = String::from_utf8_lossy(input);
    if s.contains("boom") {
        let v: Vec<u8> = Vec::new();
        let _ = v[input.len()];
    }
    if s.contains("hang") {
        std::thread::sleep(Duration::from_secs(3));
    }
    if s.contains("huge") {
        quiet_refusals();
        let mut v: Vec<u8> = Vec::new();
        let _ = v.try_reserve(1 << 36);
    }
    if s.contains("bug") {
        return Outcome::Bug("a failed check".into());
    }
    Outcome::Rejected("fine".into())
}

fn bad_seeds() -> Vec<Vec<u8>> {
    vec![b"a boom".to_vec()]
}

static BAD: Target = Target {
    name: "bad",
    about: "the engine's test target",
    seeds: bad_seeds,
    mutate: mutate::bytes,
    run: bad_run,
    max_len: 64,
    alloc_limit: 1 << 30,
    test_iterations: 1,
};

#[test]
fn fuzz_engine_catches_panics_hangs_huge_allocations_and_failed_checks() {
    let t = &BAD;
    let panic = run_input(t, b"boom", Duration::from_secs(5)).unwrap_err();
    assert_eq!(panic.kind, FindingKind::Panic);
    assert!(
        panic.message.contains("index out of bounds"),
        "{}",
        panic.message
    );
    assert!(panic.message.contains("tests.rs"), "{}", panic.message);
    let huge = run_input(t, b"huge", Duration::from_secs(5)).unwrap_err();
    assert_eq!(huge.kind, FindingKind::HugeAllocation);
    assert!(
        huge.message.contains(&(1u64 << 36).to_string()),
        "{}",
        huge.message
    );
    let bug = run_input(t, b"bug", Duration::from_secs(5)).unwrap_err();
    assert_eq!(bug.kind, FindingKind::Bug);
    assert_eq!(
        run_input(t, b"ok", Duration::from_secs(5)).unwrap(),
        Outcome::Rejected("fine".into())
    );
    let hang = run_input(t, b"hang", Duration::from_millis(300)).unwrap_err();
    assert_eq!(hang.kind, FindingKind::Hang);
    // A run records the panic once, with a seed that reproduces it.
    let budget = Budget {
        iterations: Some(200),
        seconds: None,
        case_timeout: Duration::from_secs(5),
        seeds_first: true,
    };
    let stats = run(t, 1, &budget, Duration::from_secs(3600), |_| {});
    assert!(stats.finding_count > 0);
    let f = stats
        .findings
        .iter()
        .find(|f| f.kind == FindingKind::Panic)
        .expect("the seed panics");
    assert_eq!(f.input, b"a boom");
    // Shrinking keeps the failure.
    let small = minimize(
        b"xxxxxxxxboomyyyyyyy",
        500,
        |b| matches!(run_input(t, b, Duration::from_secs(5)), Err(f) if f.kind == FindingKind::Panic),
    );
    assert_eq!(small, b"boom");
}
