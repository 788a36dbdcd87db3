//! `fuzz`: long seeded mutation-fuzzing runs of the parsers of user files (the engine and the
//! targets are `kernels-tests/fuzz/`, shared with the bounded runs of `cargo test --release
//! fuzz`).

#[path = "../../kernels-tests/fuzz/mod.rs"]
mod fuzz;

use std::process::ExitCode;
use std::time::Duration;

const USAGE: &str = "\
fuzz: seeded mutation fuzzing of hopgpu's parsers of user files

USAGE:
  fuzz [--target NAME|all] [--seconds N | --iterations N] [--seed S] [--timeout S] [--strict]
  fuzz --target NAME --reproduce CASE_SEED [--write FILE] [--minimize]
  fuzz --target NAME --input FILE [--write FILE] [--minimize | --minimize-while TEXT]
  fuzz --list
  fuzz --help

OPTIONS:
  --target NAME|all   which target (default: all, one after the other)
  --seconds N         run each target for N seconds (default: 60)
  --iterations N      run each target for N cases instead
  --seed S            base seed of the run (default: 1); case i has seed f(S, i)
  --timeout S         a case running longer than S seconds is a hang (default: 5)
  --strict            known problems owned elsewhere also fail the run
  --reproduce SEED    run the one case of that case seed (printed with every finding)
  --input FILE        run FILE as the input (e.g. kernels-tests/fuzz/regressions/*)
  --write FILE        write the case's input to FILE (after --minimize: the shrunk input)
  --minimize          shrink the failing input while it fails the same way
  --minimize-while T  shrink the input while its outcome (error, finding) contains the text T
                      (e.g. to cut a regression input for a finding that is fixed already)

Progress is printed every 10 s. The exit status is 1 when a panic, hang, huge allocation or
failed check was found (each printed with the case seed that reproduces it), 0 otherwise.
";

struct Options {
    target: String,
    seconds: Option<f64>,
    iterations: Option<u64>,
    seed: u64,
    timeout: f64,
    strict: bool,
    reproduce: Option<u64>,
    input: Option<String>,
    write: Option<String>,
    minimize: bool,
    minimize_while: Option<String>,
    list: bool,
}

fn parse_u64(s: &str) -> Option<u64> {
    match s.strip_prefix("0x") {
        Some(h) => u64::from_str_radix(h, 16).ok(),
        None => s.parse().ok(),
    }
}

fn parse(args: &[String]) -> Result<Option<Options>, String> {
    let mut o = Options {
        target: "all".into(),
        seconds: None,
        iterations: None,
        seed: 1,
        timeout: 5.0,
        strict: false,
        reproduce: None,
        input: None,
        write: None,
        minimize: false,
        minimize_while: None,
        list: false,
    };
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let mut value = |n: &str| it.next().cloned().ok_or(format!("{n} needs a value"));
        match a.as_str() {
            "-h" | "--help" => return Ok(None),
            "--list" => o.list = true,
            "--strict" => o.strict = true,
            "--minimize" => o.minimize = true,
            "--target" => o.target = value(a)?,
            "--write" => o.write = Some(value(a)?),
            "--input" => o.input = Some(value(a)?),
            "--minimize-while" => o.minimize_while = Some(value(a)?),
            "--seconds" => {
                let v = value(a)?;
                o.seconds = Some(
                    v.parse()
                        .ok()
                        .filter(|s: &f64| *s > 0.0)
                        .ok_or(format!("--seconds: `{v}` is not a positive number"))?,
                );
            }
            "--timeout" => {
                let v = value(a)?;
                o.timeout = v
                    .parse()
                    .ok()
                    .filter(|s: &f64| *s > 0.0)
                    .ok_or(format!("--timeout: `{v}` is not a positive number"))?;
            }
            "--iterations" => {
                let v = value(a)?;
                o.iterations =
                    Some(parse_u64(&v).ok_or(format!("--iterations: `{v}` is not a count"))?);
            }
            "--seed" => {
                let v = value(a)?;
                o.seed = parse_u64(&v).ok_or(format!("--seed: `{v}` is not a number"))?;
            }
            "--reproduce" => {
                let v = value(a)?;
                o.reproduce =
                    Some(parse_u64(&v).ok_or(format!("--reproduce: `{v}` is not a seed"))?);
            }
            other => return Err(format!("unknown argument `{other}`")),
        }
    }
    if (o.reproduce.is_some() || o.input.is_some()) && o.target == "all" {
        return Err("--reproduce and --input need --target NAME".into());
    }
    if (o.minimize || o.minimize_while.is_some()) && o.reproduce.is_none() && o.input.is_none() {
        return Err("--minimize needs --reproduce or --input".into());
    }
    Ok(Some(o))
}

fn single(o: &Options, t: &'static fuzz::Target) -> Result<bool, String> {
    let timeout = Duration::from_secs_f64(o.timeout);
    let input = match (&o.input, o.reproduce) {
        (Some(p), _) => std::fs::read(p).map_err(|e| format!("{p}: {e}"))?,
        (None, Some(seed)) => fuzz::case_input(t, &(t.seeds)(), seed),
        (None, None) => unreachable!("checked by parse"),
    };
    let first = fuzz::run_input_as(t, o.reproduce.unwrap_or(0), &input, timeout);
    let mut out = input.clone();
    if let Some(text) = &o.minimize_while {
        let says = |r: &Result<fuzz::Outcome, fuzz::Finding>| match r {
            Ok(outcome) => format!("{outcome:?}").contains(text.as_str()),
            Err(f) => f.message.contains(text.as_str()),
        };
        if !says(&first) {
            return Err(format!("the outcome does not contain `{text}`: {first:?}"));
        }
        out = fuzz::minimize(&input, 4000, |b| says(&fuzz::run_input(t, b, timeout)));
        println!("shrunk from {} to {} bytes", input.len(), out.len());
    }
    let failed = match &first {
        Ok(outcome) => {
            println!("{}: {outcome:?}", t.name);
            false
        }
        Err(f) => {
            println!("{f}");
            if o.minimize {
                let (kind, message) = (f.kind, f.message.clone());
                let tries = if kind == fuzz::FindingKind::Hang {
                    40
                } else {
                    4000
                };
                out = fuzz::minimize(
                    &input,
                    tries,
                    |b| matches!(fuzz::run_input(t, b, timeout), Err(g) if g.kind == kind && fuzz::same_shape(&g.message, &message)),
                );
                println!("shrunk from {} to {} bytes", input.len(), out.len());
            }
            true
        }
    };
    if let Some(w) = &o.write {
        std::fs::write(w, &out).map_err(|e| format!("{w}: {e}"))?;
        println!("wrote {} bytes to {w}", out.len());
    }
    Ok(failed)
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let o = match parse(&args) {
        Ok(Some(o)) => o,
        Ok(None) => {
            print!("{USAGE}");
            return ExitCode::SUCCESS;
        }
        Err(e) => {
            eprintln!("error: {e}\n\nrun `fuzz --help` for usage");
            return ExitCode::from(2);
        }
    };
    if o.list {
        for t in fuzz::targets() {
            println!("{:<18} {}", t.name, t.about);
        }
        return ExitCode::SUCCESS;
    }
    let chosen: Vec<&'static fuzz::Target> = if o.target == "all" {
        fuzz::targets()
    } else {
        match fuzz::target(&o.target) {
            Some(t) => vec![t],
            None => {
                let names: Vec<&str> = fuzz::targets().iter().map(|t| t.name).collect();
                eprintln!(
                    "error: no target `{}` (targets: {}, all)",
                    o.target,
                    names.join(", ")
                );
                return ExitCode::from(2);
            }
        }
    };
    if o.reproduce.is_some() || o.input.is_some() {
        return match single(&o, chosen[0]) {
            Ok(false) => ExitCode::SUCCESS,
            Ok(true) => ExitCode::FAILURE,
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::from(2)
            }
        };
    }
    let budget = fuzz::Budget {
        iterations: o.iterations,
        seconds: if o.iterations.is_some() {
            o.seconds
        } else {
            Some(o.seconds.unwrap_or(60.0))
        },
        case_timeout: Duration::from_secs_f64(o.timeout),
        seeds_first: true,
    };
    println!(
        "fuzz: base seed {:#x}, case timeout {} s",
        o.seed, o.timeout
    );
    let mut failed = false;
    for t in chosen {
        println!("== {}: {}", t.name, t.about);
        let stats = fuzz::run(t, o.seed, &budget, Duration::from_secs(10), |s| {
            println!(
                "   {}: {} cases ({:.0}/s), {} accepted, {} rejected, {} finding(s), {} known",
                t.name,
                s.iterations,
                s.iterations as f64 / s.elapsed.as_secs_f64().max(1e-9),
                s.accepted,
                s.rejected,
                s.finding_count,
                s.known.values().sum::<u64>()
            );
        });
        println!(
            "   {}: done, {} cases in {:.1} s, {} accepted, {} rejected, slowest {:.1} ms (case seed {:#x})",
            t.name,
            stats.iterations,
            stats.elapsed.as_secs_f64(),
            stats.accepted,
            stats.rejected,
            stats.slowest.0.as_secs_f64() * 1e3,
            stats.slowest.1
        );
        for (k, n) in &stats.known {
            println!("   known ({n}×): {k}");
        }
        for f in &stats.findings {
            println!("   {f}");
        }
        if !stats.findings.is_empty() || (o.strict && !stats.known.is_empty()) {
            failed = true;
        }
        if stats.hung {
            println!("   (the hung case is still running; the next target starts anyway)");
        }
    }
    if failed {
        println!("fuzz: FAILED (see the findings above)");
        // A hung worker may still be running: exit without waiting for it.
        std::process::exit(1);
    }
    println!("fuzz: no findings");
    ExitCode::SUCCESS
}
