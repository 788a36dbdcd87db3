//! The golden-case runner: every `*.safetensors` case in `../shared/golden` (or
//! `HOPGPU_GOLDEN_DIR`) of a supported kind must reproduce the reference framework within the
//! case's tolerance; unsupported kinds are listed as skipped. One line per case:
//! `file  kind  pass|skip|FAIL  errors…` (see them with `cargo test --release golden -- --nocapture`).

use std::path::PathBuf;

use crate::common::{gpu, rel_err};
use hopgpu::nn::{DecoderConfig, Loader, TransformerDecoder, WeightStore};
use hopgpu::PlanBuilder;

fn golden_dir() -> PathBuf {
    match std::env::var("HOPGPU_GOLDEN_DIR") {
        Ok(d) if !d.is_empty() => PathBuf::from(d),
        _ => PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/golden"),
    }
}

/// Measured errors of one case, `(what, relative error)`; `None` when the kind is unsupported.
type Outcome = Option<Result<Vec<(String, f64)>, String>>;

fn run_case(kind: &str, store: &WeightStore) -> Outcome {
    match kind {
        "torch_transformer_decoder" => Some(decoder_case(store).map_err(|e| e.to_string())),
        _ => None,
    }
}

fn input(store: &WeightStore, name: &str) -> hopgpu::Result<(Vec<f32>, Vec<usize>)> {
    let full = format!("input.{name}");
    let shape = store
        .get(&full)
        .map(|t| t.shape.clone())
        .unwrap_or_default();
    Ok((store.f32(&full, None)?, shape))
}

fn decoder_case(store: &WeightStore) -> hopgpu::Result<Vec<(String, f64)>> {
    let config: DecoderConfig = serde_json::from_str(store.metadata("config").unwrap_or("{}"))
        .map_err(|e| hopgpu::Error::format(store.source(), format!("config: {e}")))?;
    let (tgt, ts) = input(store, "tgt")?;
    let (mem, ms) = input(store, "memory")?;
    let expected = store.f32("expected.output", None)?;
    let g = gpu();
    let mut loader = Loader::new(g, store, "weights.");
    let decoder = TransformerDecoder::load(&mut loader, "", &config)?;
    loader.finish("")?;
    let t_in = g.upload("tgt", &ts, &tgt)?;
    let m_in = g.upload("memory", &ms, &mem)?;
    let mut plan = PlanBuilder::new(g);
    let (tv, mv) = (plan.external(&t_in), plan.external(&m_in));
    let y = decoder.forward(&mut plan, tv, mv)?;
    plan.keep(y);
    let plan = plan.build()?;
    plan.run(g)?;
    let gpu_out = g.download(plan.output(y).expect("kept output"))?;
    let cpu_out = hopgpu::nn::decoder::cpu::forward(
        store, "weights.", &config, &tgt, &mem, ts[0], ts[1], ms[1],
    )?;
    Ok(vec![
        ("gpu".into(), rel_err(&gpu_out, &expected)),
        ("cpu".into(), rel_err(&cpu_out, &expected)),
    ])
}

#[test]
fn golden_cases() {
    let dir = golden_dir();
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| {
            panic!(
                "golden directory {} (set HOPGPU_GOLDEN_DIR): {e}",
                dir.display()
            )
        })
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "safetensors"))
        .collect();
    files.sort();
    assert!(!files.is_empty(), "no golden cases in {}", dir.display());
    let mut failures = Vec::new();
    let mut passed = 0;
    for path in &files {
        let file = path.file_name().unwrap().to_string_lossy().to_string();
        let store = match WeightStore::open(path) {
            Ok(s) => s,
            Err(e) => {
                println!("{file:<48} {:<28} FAIL  {e}", "?");
                failures.push(file);
                continue;
            }
        };
        let kind = store.metadata("kind").unwrap_or("?").to_string();
        let tol: f64 = store
            .metadata("tolerance")
            .and_then(|t| t.parse().ok())
            .unwrap_or(1e-4);
        match run_case(&kind, &store) {
            None => println!("{file:<48} {kind:<28} skip  (kind not supported yet)"),
            Some(Err(e)) => {
                println!("{file:<48} {kind:<28} FAIL  {e}");
                failures.push(file);
            }
            Some(Ok(errs)) => {
                let ok = errs.iter().all(|(_, e)| *e <= tol);
                let detail: Vec<String> =
                    errs.iter().map(|(w, e)| format!("{w} {e:.2e}")).collect();
                println!(
                    "{file:<48} {kind:<28} {}  {} (tolerance {tol:.0e})",
                    if ok { "pass" } else { "FAIL" },
                    detail.join(", ")
                );
                if ok {
                    passed += 1;
                } else {
                    failures.push(file);
                }
            }
        }
    }
    println!(
        "golden: {passed} passed, {} failed, {} skipped",
        failures.len(),
        files.len() - passed - failures.len()
    );
    assert!(failures.is_empty(), "golden cases failed: {failures:?}");
    assert!(
        passed > 0,
        "no golden case of a supported kind ran in {}",
        dir.display()
    );
}
