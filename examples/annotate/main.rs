//! The EPIC-Contact annotation tool: a web page served on localhost over one sample folder
//! (a published EC-fit input folder, see `README.md`): paint the hand's contact, see each
//! region's contact axis, click its start and direction on the object, see the transferred
//! patch, save `contact_vertices_bodyparts.json`, `contact_vertices_sparse.json` and
//! `corresponding_contacts.json`, and run EC-fit with progress.

mod tool;

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

const USAGE: &str = "\
usage: annotate DIR [--port N] [--mano FILE|DIR]

Serves the annotation page for the sample folder DIR on http://127.0.0.1:N/ (default port
8790; 0 picks a free one). Bound to 127.0.0.1 only.

DIR is a published EC-fit input folder (examples/annotate/README.md): frame_*.jpg,
{left,right}_hand_posed_mesh.ply, object.obj, and, for EC-fit, wilor_output.pkl,
hand_mask.png, object_mask.png (occ_obj_mask.png optional). The side and category come from
the folder's name (P01_01_70386_70723_left_saucepan). Saving writes
contact_vertices_bodyparts.json, contact_vertices_sparse.json and corresponding_contacts.json
into DIR; EC-fit from the page writes its results into DIR/fit/ (as fit --ecfit DIR --out
DIR/fit).

--mano: the MANO model (MANO_RIGHT.pkl / MANO_LEFT.pkl, a .safetensors, or their folder) for
the hand regions and EC-fit's stage 3; without it the synthetic stand-in is used.";

fn run(args: Vec<String>) -> Result<(), String> {
    let mut dir = None;
    let mut port: u16 = 8790;
    let mut mano = None;
    let mut it = args.into_iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--help" | "-h" => {
                println!("{USAGE}");
                return Ok(());
            }
            "--port" => {
                let v = it.next().ok_or("--port needs a number")?;
                port = v
                    .parse()
                    .map_err(|_| format!("--port takes 0 to 65535, not `{v}`"))?;
            }
            "--mano" => mano = Some(PathBuf::from(it.next().ok_or("--mano needs a path")?)),
            o if o.starts_with('-') => return Err(format!("unknown argument `{o}` (see --help)")),
            o => dir = Some(PathBuf::from(o)),
        }
    }
    let dir = dir.ok_or("give the sample folder DIR (see --help)")?;
    let name = dir.file_name().and_then(|n| n.to_str()).unwrap_or("");
    let (side, _) = hopgpu::fit::ecfit::side_and_category(name);
    let model =
        hopgpu::hand::model_or_synthetic(mano.as_deref(), side).map_err(|e| e.to_string())?;
    let session = tool::session::Session::open(&dir, &model)?;
    let listener = tool::bind(port).map_err(|e| format!("127.0.0.1:{port}: {e}"))?;
    let addr = listener.local_addr().map_err(|e| e.to_string())?;
    println!("annotating {} on http://{addr}/", dir.display());
    let server = Arc::new(tool::Server::new(session, mano, None));
    tool::serve(server, listener);
    Ok(())
}

fn main() -> ExitCode {
    match run(std::env::args().skip(1).collect()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
