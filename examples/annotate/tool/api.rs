//! The JSON API the page talks to. Every handler checks its input and answers an
//! [`HttpError`] naming the field at fault; nothing here unwraps request data.
//!
//! | method, path | body / query | answer |
//! | --- | --- | --- |
//! | `GET /api/sample` | | folder, side, category, hand (dense vertices, faces, regions), object, painting, axes, transfers |
//! | `GET /api/image` | | the frame |
//! | `POST /api/paint` | `{"vertex": id}` or `{"face": f, "bary": [b0,b1,b2]}`, `radius_mm`, `mode` (`draw`/`erase`), `region` (optional) | `{"painted": [ids], "changed": n, "axes" (the brush region's; null: none), "transfers"}` |
//! | `POST /api/clear` | `{"region": name}` (optional) | `{"painted": [ids], "axes", "transfers"}` |
//! | `GET /api/axis?region=R` | | `{"start": [x,y,z], "direction": [..], "length": m}` (hand, camera frame) |
//! | `POST /api/transfer` | `{"region", "start": {"face","bary"}, "toward": {"face","bary"}}` | `{"hand": [ids], "points": [[x,y,z]], "clamped": n}` (object frame) |
//! | `POST /api/save` | | `{"files": [paths]}` |
//! | `POST /api/fit` | [`FitRequest`] | `{"started": true}` |
//! | `GET /api/fit` | | [`super::fitjob::FitStatus`] |
//! | `GET /api/script` | | the scripted session set by the caller of the server (tests) |
//! | `POST /api/log`, `GET /api/log` | `{"message": text}` | the page's log |

use serde_json::{json, Value};

use super::body::Body;
use super::fitjob::{self, FitRequest};
use super::http::{HttpError, Request, Response};
use super::session::Session;
use super::Server;
use hopgpu::annotate::paint::{Brush, BrushMode};
use hopgpu::annotate::regions::{Region, REGIONS};
use hopgpu::annotate::surface::{Surface, SurfacePoint};

/// Largest brush radius, millimetres.
const MAX_RADIUS_MM: f64 = 100.0;
/// Longest log kept, lines.
const MAX_LOG: usize = 1000;

fn region(name: &str, field: &str) -> Result<Region, HttpError> {
    Region::from_name(name).ok_or_else(|| {
        HttpError::bad(format!(
            "{field}: unknown region `{name}` (fingers, thumb or palm)"
        ))
    })
}

/// The keys of a surface point: `{"face": f, "bary": [b0, b1, b2]}` or `{"vertex": v}`.
const POINT_KEYS: [&str; 3] = ["face", "bary", "vertex"];

/// A point on a surface from a body's `face` and `bary`, or `vertex`; `field` names it.
fn point(s: &Surface, b: &Body, field: &str) -> Result<SurfacePoint, HttpError> {
    let bad = |e: hopgpu::Error| HttpError::new(422, format!("{field}: {e}"));
    match (
        b.u32_opt("face")?,
        b.array_opt::<3>("bary")?,
        b.u32_opt("vertex")?,
    ) {
        (Some(f), Some(w), None) => s.point(f, w).map_err(bad),
        (None, None, Some(v)) => s.vertex_point(v).map_err(bad),
        _ => Err(HttpError::bad(format!(
            "{field}: give either `face` and `bary` or `vertex`"
        ))),
    }
}

fn v3(p: [f64; 3]) -> Value {
    json!([p[0], p[1], p[2]])
}

fn flat(v: &[[f64; 3]]) -> Vec<f32> {
    v.iter().flatten().map(|&x| x as f32).collect()
}

fn axes(s: &Session) -> Value {
    let mut out = serde_json::Map::new();
    for r in REGIONS {
        if let Ok(a) = s.axis(r) {
            out.insert(r.name().into(), axis_json(s, &a));
        }
    }
    Value::Object(out)
}

fn axis_json(s: &Session, a: &hopgpu::annotate::transfer::HandAxis) -> Value {
    json!({
        "start": v3(s.hand.position(&a.start)),
        "direction": v3(a.direction),
        "length": a.length,
    })
}

fn transfers(s: &Session) -> Value {
    let mut out = serde_json::Map::new();
    for t in s.transfers.iter().flatten() {
        out.insert(t.region.name().into(), transfer_json(s, t));
    }
    Value::Object(out)
}

fn transfer_json(s: &Session, t: &hopgpu::annotate::transfer::Transferred) -> Value {
    let points: Vec<Value> = t
        .pairs
        .iter()
        .map(|(_, p)| v3(s.object.position(p)))
        .collect();
    json!({
        "hand": t.pairs.iter().map(|p| p.0).collect::<Vec<_>>(),
        "points": points,
        "clamped": t.clamped.len(),
    })
}

fn sample(s: &Session) -> Value {
    let regions: Vec<u8> = s
        .regions
        .of_vertex
        .iter()
        .map(|r| REGIONS.iter().position(|x| x == r).unwrap_or(0) as u8)
        .collect();
    json!({
        "folder": s.dir.display().to_string(),
        "side": if s.side == hopgpu::hand::Side::Left { "left" } else { "right" },
        "category": s.category,
        "transfer_hand": s.transfer_hand,
        "regions": REGIONS.iter().map(|r| r.name()).collect::<Vec<_>>(),
        "hand": {"vertices": flat(&s.hand.vertices), "faces": s.hand.faces, "region": regions},
        "object": {"vertices": flat(&s.object.vertices), "faces": s.object.faces},
        "painted": s.painting.vertices(),
        "axes": axes(s),
        "transfers": transfers(s),
    })
}

fn locked(server: &Server) -> Result<std::sync::MutexGuard<'_, Session>, HttpError> {
    server
        .session
        .lock()
        .map_err(|_| HttpError::new(500, "the session is poisoned by an earlier internal error"))
}

/// Routes one request.
pub fn handle(server: &Server, req: &Request) -> Result<Response, HttpError> {
    let m = req.method.as_str();
    let route = req.path.as_str();
    match (m, route) {
        ("GET", "/" | "/index.html") => Ok(Response::bytes(
            "text/html; charset=utf-8",
            super::INDEX_HTML.as_bytes().to_vec(),
        )),
        ("GET", "/app.js") => Ok(Response::bytes(
            "text/javascript; charset=utf-8",
            super::APP_JS.as_bytes().to_vec(),
        )),
        ("GET", "/style.css") => Ok(Response::bytes(
            "text/css; charset=utf-8",
            super::STYLE_CSS.as_bytes().to_vec(),
        )),
        ("GET", "/api/sample") => Ok(Response::json(&sample(&*locked(server)?))),
        ("GET", "/api/image") => {
            let s = locked(server)?;
            Ok(Response::bytes(s.image.1, s.image.0.clone()))
        }
        ("POST", "/api/paint") => {
            let keys = [&POINT_KEYS[..], &["radius_mm", "mode", "region"]].concat();
            let p = Body::parse(req, &keys, false)?;
            let radius_mm = p.f64("radius_mm")?;
            if !(0.0..=MAX_RADIUS_MM).contains(&radius_mm) {
                return Err(HttpError::bad(format!(
                    "radius_mm: {radius_mm} is not a radius from 0 to {MAX_RADIUS_MM} mm"
                )));
            }
            let mode = p.str("mode")?;
            let region = p
                .str_opt("region")?
                .map(|r| region(r, "region"))
                .transpose()?;
            let mut s = locked(server)?;
            let centre = point(&s.hand, &p, "paint")?;
            let mode = match mode {
                "draw" => BrushMode::Add,
                "erase" => BrushMode::Erase,
                o => return Err(HttpError::bad(format!("mode: `{o}` is not draw or erase"))),
            };
            let brush = Brush {
                centre,
                radius: radius_mm * 1e-3,
                mode,
                region,
            };
            let s = &mut *s;
            let changed = s
                .painting
                .apply(&s.hand, Some(&s.regions), &brush)
                .map_err(|e| HttpError::new(422, format!("paint: {e}")))?;
            s.drop_stale_transfers();
            // The axes of the regions the stroke could change (each costs log maps).
            let axes = match region {
                Some(r) => json!({ r.name(): s.axis(r).ok().map(|a| axis_json(s, &a)) }),
                None => axes(s),
            };
            Ok(Response::json(&json!({
                "painted": s.painting.vertices(),
                "changed": changed,
                "axes": axes,
                "transfers": transfers(s),
            })))
        }
        ("POST", "/api/clear") => {
            let c = Body::parse(req, &["region"], true)?;
            let which = c
                .str_opt("region")?
                .map(|r| region(r, "region"))
                .transpose()?;
            let mut s = locked(server)?;
            let s = &mut *s;
            match which {
                None => s.painting = hopgpu::annotate::paint::Painting::new(s.hand.vertices.len()),
                Some(r) => {
                    for v in s.regions.vertices(r) {
                        if let Some(p) = s.painting.painted.get_mut(v as usize) {
                            *p = false;
                        }
                    }
                }
            }
            s.drop_stale_transfers();
            Ok(Response::json(&json!({
                "painted": s.painting.vertices(),
                "axes": axes(s),
                "transfers": transfers(s),
            })))
        }
        ("GET", "/api/axis") => {
            let name = req
                .param("region")
                .ok_or_else(|| HttpError::bad("query: missing `region`"))?;
            let r = region(name, "region")?;
            let s = locked(server)?;
            let a = s.axis(r).map_err(|e| HttpError::new(422, e))?;
            Ok(Response::json(&axis_json(&s, &a)))
        }
        ("POST", "/api/transfer") => {
            let t = Body::parse(req, &["region", "start", "toward"], false)?;
            let r = region(t.str("region")?, "region")?;
            let (a, b) = (
                t.object("start", &POINT_KEYS)?,
                t.object("toward", &POINT_KEYS)?,
            );
            let mut s = locked(server)?;
            let start = point(&s.object, &a, "start")?;
            let toward = point(&s.object, &b, "toward")?;
            s.transfer(r, &start, &toward)
                .map_err(|e| HttpError::new(422, format!("transfer: {e}")))?;
            let i = REGIONS.iter().position(|&x| x == r).unwrap_or(0);
            let out = match &s.transfers[i] {
                Some(done) => transfer_json(&s, done),
                None => Value::Null,
            };
            Ok(Response::json(&out))
        }
        ("POST", "/api/save") => {
            let s = locked(server)?;
            let files = s
                .save()
                .map_err(|e| HttpError::new(422, format!("save: {e}")))?;
            let files: Vec<String> = files.iter().map(|p| p.display().to_string()).collect();
            Ok(Response::json(&json!({ "files": files })))
        }
        ("POST", "/api/fit") => {
            let b = Body::parse(req, &["preset", "inits", "steps", "render_size"], true)?;
            let steps = match b.array_opt::<3>("steps")? {
                Some(s) if s.iter().all(|x| *x >= 0.0 && x.fract() == 0.0 && *x <= 1e6) => {
                    Some(s.map(|x| x as usize))
                }
                Some(s) => {
                    return Err(HttpError::bad(format!(
                        "POST /api/fit: `steps` must be three whole numbers of steps, not {s:?}"
                    )))
                }
                None => None,
            };
            let f = FitRequest {
                preset: b.str_opt("preset")?.map(str::to_string),
                inits: b.usize_opt("inits")?,
                steps,
                render_size: b.usize_opt("render_size")?,
            };
            let cfg = fitjob::config(&f).map_err(HttpError::bad)?;
            let dir = locked(server)?.dir.clone();
            if !dir.join(super::session::PICO).is_file() {
                return Err(HttpError::new(
                    409,
                    format!(
                        "no {} in {} yet: save the annotation first",
                        super::session::PICO,
                        dir.display()
                    ),
                ));
            }
            fitjob::start(dir, server.mano.clone(), cfg, server.fit.clone())
                .map_err(|e| HttpError::new(409, e))?;
            Ok(Response::json(&json!({"started": true})))
        }
        ("GET", "/api/fit") => {
            let s = server
                .fit
                .lock()
                .map_err(|_| HttpError::new(500, "the fit status is poisoned"))?;
            Ok(Response::json(&json!(*s)))
        }
        ("GET", "/api/script") => match &server.script {
            Some(s) => Ok(Response::json(s)),
            None => Err(HttpError::new(
                404,
                "no scripted session was given to this server",
            )),
        },
        ("POST", "/api/log") => {
            let l = Body::parse(req, &["message"], false)?;
            let message = l.str("message")?;
            let mut log = server
                .log
                .lock()
                .map_err(|_| HttpError::new(500, "the log is poisoned"))?;
            if log.len() < MAX_LOG {
                log.push(message.chars().take(2000).collect());
            }
            Ok(Response::json(&json!({"lines": log.len()})))
        }
        ("GET", "/api/log") => {
            let log = server
                .log
                .lock()
                .map_err(|_| HttpError::new(500, "the log is poisoned"))?;
            Ok(Response::json(&json!(*log)))
        }
        (
            _,
            "/" | "/index.html" | "/app.js" | "/style.css" | "/api/sample" | "/api/image"
            | "/api/paint" | "/api/clear" | "/api/axis" | "/api/transfer" | "/api/save"
            | "/api/fit" | "/api/script" | "/api/log",
        ) => Err(HttpError::new(
            405,
            format!("{m} is not allowed on {route}"),
        )),
        _ => Err(HttpError::new(404, format!("no such path: {route}"))),
    }
}
