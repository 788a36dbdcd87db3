use crate::common::*;
use hopgpu::gpu::Gpu;
use hopgpu::kernels::elementwise;
use hopgpu::PlanBuilder;

/// A chain out = ((a + b) + b) + ... through `steps` intermediates.
fn chain(
    gpu: &Gpu,
    steps: usize,
    n: usize,
    a: &[f32],
    b: &[f32],
) -> (hopgpu::Plan, hopgpu::Tensor) {
    let ta = gpu.upload("a", &[n], a).unwrap();
    let tb = gpu.upload("b", &[n], b).unwrap();
    let out = gpu.upload("out", &[n], &vec![f32::NAN; n]).unwrap();
    let mut plan = PlanBuilder::new(gpu);
    let (av, bv, ov) = (plan.external(&ta), plan.external(&tb), plan.external(&out));
    let mut cur = av;
    for i in 0..steps {
        let t = plan.temp(&format!("t{i}"), &[n]).unwrap();
        elementwise::add(&mut plan, cur, bv, t).unwrap();
        cur = t;
    }
    elementwise::add(&mut plan, cur, bv, ov).unwrap();
    (plan.build().unwrap(), out)
}

#[test]
fn intermediates_share_buffers_by_liveness_and_a_run_is_one_submit() {
    // Its own device, so that other tests' submits do not touch the counter.
    let gpu = Gpu::new().unwrap();
    let n = 1000;
    let a = Rng::new(80).vec(n, 1.0);
    let b = Rng::new(81).vec(n, 1.0);
    let steps = 12;
    let (plan, out) = chain(&gpu, steps, n, &a, &b);
    assert_eq!(plan.dispatch_count(), steps + 1);
    // Each intermediate dies one step after it is born: two buffers suffice for twelve.
    let temp_bytes = (n * 4) as u64;
    assert!(
        plan.peak_bytes() < 3 * temp_bytes,
        "peak {} bytes for {steps} temps of {temp_bytes}",
        plan.peak_bytes()
    );
    let before = gpu.submit_count();
    plan.run(&gpu).unwrap();
    assert_eq!(gpu.submit_count() - before, 1, "one run = one submit");
    let got = gpu.download(&out).unwrap();
    let want: Vec<f32> = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (*x as f64 + (steps + 1) as f64 * *y as f64) as f32)
        .collect();
    assert_close("chain", &got, &want, 1e-6);
    // Running again gives the same result (intermediates are recomputed, not stale).
    plan.run(&gpu).unwrap();
    assert_close("chain rerun", &gpu.download(&out).unwrap(), &want, 1e-6);
}

#[test]
fn profiling_reports_every_dispatch_where_timestamps_exist() {
    let g = gpu();
    if !g.has_timestamps() {
        eprintln!(
            "adapter {} has no timestamp queries: profiling not tested",
            g.adapter_name()
        );
        return;
    }
    let n = 64;
    let ta = upload("a", &[n], &vec![1.0; n]);
    let out = poisoned("out", &[n]);
    let mut plan = PlanBuilder::new(g).with_profiling(true);
    let (av, ov) = (plan.external(&ta), plan.external(&out));
    let t = plan.temp("t", &[n]).unwrap();
    elementwise::add(&mut plan, av, av, t).unwrap();
    elementwise::mul(&mut plan, t, av, ov).unwrap();
    let plan = plan.build().unwrap();
    plan.run(g).unwrap();
    let prof = plan.last_profile().expect("a profile after a profiled run");
    let count: usize = prof.rows.iter().map(|r| r.1).sum();
    assert_eq!(count, 2);
    assert!(prof.table().contains("elementwise::add") && prof.table().contains("elementwise::mul"));
    assert_eq!(g.download(&out).unwrap(), vec![2.0; n]);
}

#[test]
fn plan_without_adapter_name_match_reports_the_adapters() {
    let e = Gpu::with_adapter_name(Some("no-such-adapter-xyz"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("no-such-adapter-xyz") && e.contains("HOPGPU_ADAPTER"),
        "{e}"
    );
}

#[test]
fn no_adapter_tells_a_linux_user_what_to_install() {
    let e = Gpu::with_backends(Some(wgpu::Backends::empty()), None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("mesa-vulkan-drivers"), "{e}");
}

/// Set in the child process of the test below: open a device and exit.
const CHILD_ENV: &str = "HOPGPU_TEST_OPEN_DEVICE_CHILD";

#[test]
fn opening_a_device_child() {
    if std::env::var_os(CHILD_ENV).is_some() {
        let g = Gpu::new().unwrap();
        println!("opened {}", g.adapter_name());
    }
}

#[test]
fn opening_a_device_prints_nothing_on_a_headless_machine() {
    // Mesa's device-select layer used to connect to Wayland on every adapter enumeration,
    // and libwayland printed `error: XDG_RUNTIME_DIR is invalid or not set` four times. The
    // compute-only instance has no window-system extensions, so a child process with no
    // runtime dir and no display must open a device without a word on stderr.
    let exe = std::env::current_exe().unwrap();
    let out = std::process::Command::new(exe)
        .args(["--exact", "plan::opening_a_device_child", "--nocapture"])
        .env(CHILD_ENV, "1")
        .env_remove("XDG_RUNTIME_DIR")
        .env_remove("WAYLAND_DISPLAY")
        .env_remove("DISPLAY")
        .output()
        .unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert!(out.status.success(), "child failed: {stdout}\n{stderr}");
    assert!(
        stdout.contains("opened "),
        "the child opened no device: {stdout}"
    );
    assert!(
        !stderr.contains("XDG_RUNTIME_DIR") && !stderr.contains("error"),
        "opening a device printed: {stderr}"
    );
}
