//! The annotation tool's server: a [`Server`] holding one open sample, answering the page
//! (`web/`, embedded) and its JSON API (`api.rs`) on a listener bound to 127.0.0.1 only.

pub mod api;
pub mod body;
pub mod fitjob;
pub mod http;
pub mod session;

use std::net::{Ipv4Addr, SocketAddr, TcpListener};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

/// The page.
pub const INDEX_HTML: &str = include_str!("../web/index.html");
/// Its script.
pub const APP_JS: &str = include_str!("../web/app.js");
/// Its style sheet.
pub const STYLE_CSS: &str = include_str!("../web/style.css");

/// The server's state.
pub struct Server {
    /// The open sample.
    pub session: Mutex<session::Session>,
    /// The MANO model file for EC-fit (None: the synthetic stand-in).
    pub mano: Option<PathBuf>,
    /// The EC-fit job.
    pub fit: Arc<Mutex<fitjob::FitStatus>>,
    /// A scripted session for `?script=1` (tests), served at `/api/script`.
    pub script: Option<serde_json::Value>,
    /// Lines the page logged.
    pub log: Mutex<Vec<String>>,
}

impl Server {
    /// A server for `session`.
    pub fn new(
        session: session::Session,
        mano: Option<PathBuf>,
        script: Option<serde_json::Value>,
    ) -> Server {
        Server {
            session: Mutex::new(session),
            mano,
            fit: Arc::new(Mutex::new(fitjob::FitStatus::idle())),
            script,
            log: Mutex::new(Vec::new()),
        }
    }
}

/// Binds 127.0.0.1:`port` (0: any free port). Never another interface.
pub fn bind(port: u16) -> std::io::Result<TcpListener> {
    TcpListener::bind(SocketAddr::from((Ipv4Addr::LOCALHOST, port)))
}

/// Serves connections on `listener` until it fails, each in a thread of its own.
pub fn serve(server: Arc<Server>, listener: TcpListener) {
    for stream in listener.incoming() {
        let Ok(stream) = stream else { continue };
        let server = server.clone();
        std::thread::spawn(move || {
            http::serve_connection(stream, &|req| api::handle(&server, req));
        });
    }
}
