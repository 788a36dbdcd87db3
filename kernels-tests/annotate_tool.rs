//! The annotation tool (`examples/annotate`) end to end in Debian's headless chromium: a
//! synthetic sample written as a published EC-fit folder, a scripted session in the page
//! (paint the true contact, click each region's axis start and direction on the object, save,
//! run EC-fit from the page), the saved files read back, and the fitted object against the
//! truth. Screenshots go to `target/annotate-test/`. Also: bad requests and bad files get
//! error responses naming the fault, and the server keeps serving.

#[allow(dead_code)]
#[path = "../examples/annotate/tool/mod.rs"]
mod tool;

use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use hopgpu::annotate::paint::Painting;
use hopgpu::annotate::regions::{BodyParts, REGIONS};
use hopgpu::annotate::surface::Surface;
use hopgpu::fit::synthetic::{self, SyntheticOptions, SyntheticSample};
use hopgpu::hand::dense::NUM_DENSE_VERTS;
use hopgpu::hand::model::NUM_VERTS;
use hopgpu::hand::{synthetic_hand, Side};
use hopgpu::object::Category;

/// Final object error the annotated sample must reach, mm: the synthetic benchmark's final
/// object error with contacts moved up to 5 mm (README, `hopgpu-tuned`, 16.3 mm), which is
/// what a hand-placed transfer is.
const MAX_OBJECT_ERROR_MM: f64 = 16.3;

/// `target/annotate-test/<tag>` (the test binary is `target/<profile>/deps/kernels-…`).
fn out_dir(tag: &str) -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let target = exe
        .ancestors()
        .nth(3)
        .map(Path::to_path_buf)
        .unwrap_or_else(std::env::temp_dir);
    let d = target.join("annotate-test").join(tag);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn chromium() -> PathBuf {
    for name in ["chromium", "chromium-browser"] {
        if let Ok(out) = Command::new("which").arg(name).output() {
            let p = String::from_utf8_lossy(&out.stdout).trim().to_string();
            if out.status.success() && !p.is_empty() {
                return PathBuf::from(p);
            }
        }
    }
    panic!(
        "the annotation tool's browser test needs Debian's chromium: apt-get install -y \
         chromium (.ci/run installs it when missing)"
    );
}

/// A wilor_output.pkl for the synthetic camera: the fixture with focal length 960 (the
/// synthetic camera's 480 at EC-fit's doubled render size), the box over the whole frame.
fn wilor_pkl() -> Vec<u8> {
    let here = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("kernels-tests/pickles");
    let mut b = std::fs::read(here.join("wilor_output.pkl")).unwrap();
    let mut swap = |from: Vec<u8>, to: Vec<u8>| {
        let mut n = 0;
        let mut i = 0;
        while i + from.len() <= b.len() {
            if b[i..i + from.len()] == from[..] {
                b[i..i + from.len()].copy_from_slice(&to);
                n += 1;
            }
            i += 1;
        }
        assert_eq!(n, 2, "the fixture holds each field once per side");
    };
    swap(
        8906.25f64.to_le_bytes().into(),
        960.0f64.to_le_bytes().into(),
    );
    let pair = |a: f32, c: f32| [a.to_le_bytes(), c.to_le_bytes()].concat();
    swap(pair(210.5, 120.25), pair(228.0, 128.0));
    swap(96.0f64.to_le_bytes().into(), 1824.0f64.to_le_bytes().into());
    b
}

/// Writes the synthetic sample as an EC-fit folder `root/P00_00_0_1_right_mug` (without
/// contacts: those come from the tool).
fn ecfit_folder(root: &Path, s: &SyntheticSample) -> PathBuf {
    let dir = root.join("P00_00_0_1_right_mug");
    std::fs::create_dir_all(&dir).unwrap();
    s.sample
        .image
        .as_ref()
        .unwrap()
        .save(dir.join("frame_0000000001.jpg"))
        .unwrap();
    s.sample.hand_mask.save(&dir.join("hand_mask.png")).unwrap();
    s.sample
        .object_mask
        .save(&dir.join("object_mask.png"))
        .unwrap();
    s.sample
        .occlusion_mask
        .save(&dir.join("occ_obj_mask.png"))
        .unwrap();
    let faces = synthetic_hand(Side::Right).faces;
    std::fs::write(
        dir.join("right_hand_posed_mesh.ply"),
        crate::fuzz::ecfit::ply(&s.true_hand, &faces),
    )
    .unwrap();
    let m = &s.sample.object.mesh;
    hopgpu::io::obj::write_obj(dir.join("object.obj"), "mug", &m.flat_vertices(), &m.faces)
        .unwrap();
    std::fs::write(dir.join("wilor_output.pkl"), wilor_pkl()).unwrap();
    dir
}

fn sample() -> SyntheticSample {
    synthetic::generate(
        crate::common::gpu(),
        &synthetic_hand(Side::Right),
        &SyntheticOptions {
            category: Category::Mug,
            seed: 0,
            hand_noise: false,
            contact_noise_m: 0.0,
        },
    )
    .unwrap()
}

fn point_json(p: &hopgpu::annotate::surface::SurfacePoint) -> serde_json::Value {
    serde_json::json!({"face": p.face, "bary": p.bary})
}

/// The scripted session: per region, paint its true contact vertices (radius 0), then click
/// the object where the true pose puts the hand axis's start and a point 1 cm along it; save;
/// run a short EC-fit.
fn script(dir: &Path, s: &SyntheticSample) -> serde_json::Value {
    let model = synthetic_hand(Side::Right);
    let mut session = tool::session::Session::open(dir, &model).unwrap();
    let contact: Vec<u32> = s.sample.contacts.iter().map(|c| c.hand_vertex).collect();
    session.painting = Painting::from_vertices(NUM_DENSE_VERTS, &contact).unwrap();
    let truth = Surface::new("true object", &s.true_object, &s.sample.object.mesh.faces).unwrap();
    let mut actions = vec![serde_json::json!({"op": "brush", "mode": "draw", "radius_mm": 0})];
    for r in REGIONS {
        let patch = session.painting.selection(&session.regions, r).unwrap();
        if patch.len() < 3 {
            continue;
        }
        actions.push(serde_json::json!({"op": "region", "region": r.name()}));
        for v in &patch {
            actions.push(serde_json::json!({"op": "paint", "at": {"vertex": v}}));
        }
        let axis = session.axis(r).unwrap();
        let start = session.hand.position(&axis.start);
        let ahead: [f64; 3] = std::array::from_fn(|k| start[k] + 0.01 * axis.direction[k]);
        let on = |x: [f64; 3]| truth.snap(x, 0.05).unwrap();
        actions.push(serde_json::json!({"op": "click_object", "at": point_json(&on(start))}));
        actions.push(serde_json::json!({"op": "click_object", "at": point_json(&on(ahead))}));
    }
    actions.push(serde_json::json!({"op": "save"}));
    actions.push(serde_json::json!({"op": "fit", "request": {
        "preset": "hopgpu-tuned", "inits": 4, "steps": [120, 20, 10], "render_size": 48
    }}));
    serde_json::json!({ "actions": actions })
}

fn start_server(dir: &Path, script: Option<serde_json::Value>) -> (Arc<tool::Server>, u16) {
    let session = tool::session::Session::open(dir, &synthetic_hand(Side::Right)).unwrap();
    let server = Arc::new(tool::Server::new(session, None, script));
    let listener = tool::bind(0).unwrap();
    let addr = listener.local_addr().unwrap();
    assert!(addr.ip().is_loopback(), "bound to {addr}");
    let s = server.clone();
    std::thread::spawn(move || tool::serve(s, listener));
    (server, addr.port())
}

/// Runs chromium on `url` until it writes `png` (killed after `limit`).
fn screenshot(url: &str, png: &Path, profile: &Path, limit: Duration) {
    let mut child = Command::new(chromium())
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--no-first-run",
            "--hide-scrollbars",
            "--window-size=1360,900",
            "--virtual-time-budget=120000",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg(format!("--screenshot={}", png.display()))
        .arg(url)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t = Instant::now();
    loop {
        if child.try_wait().unwrap().is_some() {
            break;
        }
        if t.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!("chromium did not finish {url} within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    assert!(
        png.is_file(),
        "chromium wrote no screenshot {}",
        png.display()
    );
    println!("screenshot: {}", png.display());
}

fn mean_error_mm(a: &[f32], b: &[f32]) -> f64 {
    assert_eq!(a.len(), b.len());
    let n = a.len() / 3;
    (0..n)
        .map(|i| {
            (0..3)
                .map(|k| (a[i * 3 + k] as f64 - b[i * 3 + k] as f64).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .sum::<f64>()
        / n as f64
        * 1e3
}

#[test]
fn annotate_tool_in_headless_chromium_paints_transfers_saves_and_fits() {
    let browser = chromium();
    let out = out_dir("session");
    let s = sample();
    let dir = ecfit_folder(&out, &s);
    let script = script(&dir, &s);
    let (server, port) = start_server(&dir, Some(script));
    let url = format!("http://127.0.0.1:{port}/");
    println!("{} on {url}", browser.display());
    screenshot(
        &format!("{url}?script=1"),
        &out.join("1-annotated.png"),
        &out.join("profile"),
        Duration::from_secs(300),
    );
    let log = server.log.lock().unwrap().clone();
    assert!(
        log.last().map(String::as_str) == Some("script done"),
        "the scripted session did not finish: {log:?}"
    );
    // The saved files: ids in range, the three region names, PICO read back by fit::pico.
    let bodyparts = BodyParts::load(
        &dir.join("contact_vertices_bodyparts.json"),
        NUM_DENSE_VERTS,
    )
    .expect("bodyparts file");
    // The sparse file is the bodyparts file's MANO image, read back by the library's reader.
    let sparse =
        BodyParts::load(&dir.join("contact_vertices_sparse.json"), NUM_VERTS).expect("sparse file");
    let dense = hopgpu::hand::dense::DenseHand::new(&synthetic_hand(Side::Right)).unwrap();
    assert_eq!(sparse, bodyparts.to_sparse(&dense.dense_to_sparse).unwrap());
    assert!(!sparse.all().is_empty());
    let text = std::fs::read_to_string(dir.join("contact_vertices_bodyparts.json")).unwrap();
    for r in REGIONS {
        assert!(text.contains(&format!("\"{}\"", r.name())), "{text}");
    }
    let mut want: Vec<u32> = s.sample.contacts.iter().map(|c| c.hand_vertex).collect();
    want.sort_unstable();
    want.dedup();
    assert_eq!(
        bodyparts.all(),
        want,
        "the painted vertices are the script's"
    );
    let m = &s.sample.object.mesh;
    let pico = hopgpu::fit::pico::load(
        &dir.join("corresponding_contacts.json"),
        &m.faces,
        m.vertices.len(),
    )
    .expect("PICO file");
    assert!(pico.dropped.is_empty(), "{:?}", pico.dropped);
    assert!(
        pico.contacts.len() >= 10,
        "{} contacts",
        pico.contacts.len()
    );
    // The transferred points lie near the true contact points (object frame).
    let object = Surface::new("object", &m.flat_vertices(), &m.faces).unwrap();
    let truth: std::collections::HashMap<u32, [f64; 3]> = s
        .sample
        .contacts
        .iter()
        .map(|c| {
            let b = [
                c.bary[0] as f64,
                c.bary[1] as f64,
                1.0 - (c.bary[0] + c.bary[1]) as f64,
            ];
            let p = object.point(c.face, b).unwrap();
            (c.hand_vertex, object.position(&p))
        })
        .collect();
    let mut dist = Vec::new();
    for c in &pico.contacts {
        let b = [
            c.bary[0] as f64,
            c.bary[1] as f64,
            1.0 - (c.bary[0] + c.bary[1]) as f64,
        ];
        let p = object.position(&object.point(c.face, b).unwrap());
        let t = truth[&c.hand_vertex];
        dist.push((0..3).map(|k| (p[k] - t[k]).powi(2)).sum::<f64>().sqrt() * 1e3);
    }
    let mean = dist.iter().sum::<f64>() / dist.len() as f64;
    println!(
        "{} contacts saved; transferred points {mean:.2} mm from the true ones on average",
        pico.contacts.len()
    );
    // EC-fit, started by the page: wait for it, then score the fitted object.
    let t = Instant::now();
    let status = loop {
        let st = server.fit.lock().unwrap().clone();
        if st.state != "running" {
            break st;
        }
        assert!(
            t.elapsed() < Duration::from_secs(900),
            "EC-fit ran past 15 min"
        );
        std::thread::sleep(Duration::from_millis(500));
    };
    assert_eq!(status.state, "done", "EC-fit: {:?}", status.error);
    screenshot(
        &url,
        &out.join("2-fitted.png"),
        &out.join("profile"),
        Duration::from_secs(120),
    );
    let fitted = |f: &str| {
        hopgpu::object::load::load_obj(dir.join("fit").join(f), Category::Mug)
            .unwrap()
            .mesh
            .flat_vertices()
    };
    let e1 = mean_error_mm(&fitted("object_stage1.obj"), &s.true_object);
    let e = mean_error_mm(&fitted("object.obj"), &s.true_object);
    let e0 = mean_error_mm(&fitted("object_initial.obj"), &s.true_object);
    println!(
        "EC-fit from the page: object error {e0:.2} mm initial, {e1:.2} mm after stage 1, \
         {e:.2} mm final (limit {MAX_OBJECT_ERROR_MM} mm), {:.1} s",
        status.seconds
    );
    assert!(
        e < MAX_OBJECT_ERROR_MM,
        "object error {e:.2} mm after EC-fit on the annotated contacts"
    );
}

/// One raw request; returns (status, body).
fn raw(port: u16, request: &[u8]) -> (u16, String) {
    let mut c = TcpStream::connect(("127.0.0.1", port)).unwrap();
    c.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
    let _ = c.write_all(request);
    let _ = c.shutdown(std::net::Shutdown::Write);
    let mut buf = Vec::new();
    let _ = c.read_to_end(&mut buf);
    let text = String::from_utf8_lossy(&buf).to_string();
    let status = text
        .split(' ')
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    let body = text.split_once("\r\n\r\n").map_or("", |x| x.1).to_string();
    (status, body)
}

fn post(port: u16, path: &str, body: &str) -> (u16, String) {
    raw(
        port,
        format!(
            "POST {path} HTTP/1.1\r\nHost: x\r\nContent-Length: {}\r\n\r\n{body}",
            body.len()
        )
        .as_bytes(),
    )
}

#[test]
fn annotate_server_answers_bad_requests_and_bad_files_with_errors_and_keeps_serving() {
    let out = out_dir("errors");
    let s = sample();
    let dir = ecfit_folder(&out, &s);
    let (_server, port) = start_server(&dir, None);
    let get = |p: &str| {
        raw(
            port,
            format!("GET {p} HTTP/1.1\r\nHost: x\r\n\r\n").as_bytes(),
        )
    };
    let cases: Vec<(u16, (u16, String), &str)> = vec![
        (400, post(port, "/api/paint", "{not json"), "body"),
        (400, post(port, "/api/paint", ""), "empty"),
        (
            422,
            post(
                port,
                "/api/paint",
                r#"{"vertex": 99999, "radius_mm": 2, "mode": "draw"}"#,
            ),
            "99999",
        ),
        (
            400,
            post(
                port,
                "/api/paint",
                r#"{"vertex": 1, "radius_mm": 2, "mode": "smear"}"#,
            ),
            "mode",
        ),
        (
            400,
            post(
                port,
                "/api/paint",
                r#"{"vertex": 1, "radius_mm": -1, "mode": "draw"}"#,
            ),
            "radius_mm",
        ),
        (
            400,
            post(
                port,
                "/api/paint",
                r#"{"vertex": 1, "radius_mm": 1, "mode": "draw", "region": "toe"}"#,
            ),
            "toe",
        ),
        (
            422,
            post(
                port,
                "/api/paint",
                r#"{"face": 1, "bary": [0.9, 0.9, 0.9], "radius_mm": 1, "mode": "draw"}"#,
            ),
            "paint",
        ),
        (
            400,
            post(
                port,
                "/api/paint",
                r#"{"vertex": 1, "radius_mm": 1, "mode": "draw", "colour": 3}"#,
            ),
            "colour",
        ),
        (422, get("/api/axis?region=thumb"), "thumb"),
        (400, get("/api/axis"), "region"),
        (
            422,
            post(
                port,
                "/api/transfer",
                r#"{"region": "palm", "start": {"face": 0, "bary": [1,0,0]}, "toward": {"face": 1, "bary": [1,0,0]}}"#,
            ),
            "palm",
        ),
        (
            422,
            post(
                port,
                "/api/transfer",
                r#"{"region": "palm", "start": {"face": 9999999, "bary": [1,0,0]}, "toward": {"vertex": 0}}"#,
            ),
            "start",
        ),
        (422, post(port, "/api/save", ""), "nothing to save"),
        (
            409,
            post(port, "/api/fit", ""),
            "corresponding_contacts.json",
        ),
        (
            400,
            post(port, "/api/fit", r#"{"preset": "fastest"}"#),
            "fastest",
        ),
        (400, post(port, "/api/fit", r#"{"inits": "four"}"#), "inits"),
        (
            400,
            post(port, "/api/fit", r#"{"steps": [1.5, 2, 3]}"#),
            "steps",
        ),
        (404, get("/api/nowhere"), "/api/nowhere"),
        (404, get("/api/script"), "script"),
        (405, get("/api/paint"), "GET"),
        (
            413,
            raw(
                port,
                b"POST /api/paint HTTP/1.1\r\nContent-Length: 999999999\r\n\r\n",
            ),
            "limit",
        ),
        (400, raw(port, b"BROKEN\r\n\r\n"), "request line"),
        (400, raw(port, b"GET / SPDY/3\r\n\r\n"), "protocol"),
        (
            400,
            raw(
                port,
                b"POST /api/paint HTTP/1.1\r\nContent-Length: 50\r\n\r\n{}",
            ),
            "Content-Length",
        ),
        (
            431,
            raw(
                port,
                format!("GET /{} HTTP/1.1\r\n\r\n", "a".repeat(10_000)).as_bytes(),
            ),
            "longer",
        ),
    ];
    for (i, (want, (status, body), names)) in cases.iter().enumerate() {
        let v: serde_json::Value =
            serde_json::from_str(body).unwrap_or_else(|_| panic!("case {i}: not JSON: {body}"));
        let msg = v["error"]
            .as_str()
            .unwrap_or_else(|| panic!("case {i}: {body}"));
        assert!(
            msg.contains(names),
            "case {i}: `{msg}` should name `{names}`"
        );
        assert_eq!(status, want, "case {i}: `{msg}`");
    }
    // Still serving, and a good stroke works.
    let (code, body) = get("/api/sample");
    assert_eq!(code, 200);
    assert!(body.contains("\"side\":\"right\""));
    // Transfers measure patches on the flat pool hand nearest the folder's WiLoR pose.
    assert!(
        body.contains("\"transfer_hand\":\"flat pool hand "),
        "{}",
        &body[..body.len().min(400)]
    );
    let (code, body) = post(
        port,
        "/api/paint",
        r#"{"vertex": 100, "radius_mm": 3, "mode": "draw", "region": "palm"}"#,
    );
    assert_eq!(code, 200, "{body}");
    // Bad and missing files name the file.
    let model = synthetic_hand(Side::Right);
    let open_err = |d: &Path| match tool::session::Session::open(d, &model) {
        Ok(_) => panic!("{} opened", d.display()),
        Err(e) => e,
    };
    std::fs::write(
        dir.join("contact_vertices_bodyparts.json"),
        r#"{"fingers": [5000]}"#,
    )
    .unwrap();
    let e = open_err(&dir);
    assert!(e.contains("contact_vertices_bodyparts.json"), "{e}");
    std::fs::write(dir.join("object.obj"), "v 0 0 nan\nf 1 2 3\n").unwrap();
    std::fs::remove_file(dir.join("contact_vertices_bodyparts.json")).unwrap();
    let e = open_err(&dir);
    assert!(e.contains("object.obj"), "{e}");
    std::fs::remove_file(dir.join("object.obj")).unwrap();
    assert!(open_err(&dir).contains("object.obj"));
    std::fs::remove_file(dir.join("right_hand_posed_mesh.ply")).unwrap();
    assert!(open_err(&dir).contains("right_hand_posed_mesh.ply"));
    std::fs::write(dir.join("frame_0000000001.jpg"), b"not a jpeg").unwrap();
    assert!(open_err(&dir).contains("frame_0000000001.jpg"));
}
