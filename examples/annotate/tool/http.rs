//! A minimal HTTP/1.1 server half: one request per connection (`Connection: close`), the
//! request line, headers and a `Content-Length` body, each with a size limit. Nothing here
//! panics on what a client sends: every fault is an [`HttpError`] with a status and a message
//! naming what is wrong, answered as JSON `{"error": "..."}`.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::time::Duration;

/// Longest request line or header line, bytes.
pub const MAX_LINE: usize = 8 * 1024;
/// Most header lines.
pub const MAX_HEADERS: usize = 64;
/// Largest request body, bytes (a painting or a script is a few hundred KiB at most).
pub const MAX_BODY: usize = 4 * 1024 * 1024;

/// A parsed request.
#[derive(Debug)]
pub struct Request {
    /// `GET`, `POST`, …
    pub method: String,
    /// The path without the query, e.g. `/api/paint`.
    pub path: String,
    /// `key=value` pairs of the query, in order (no percent-decoding beyond `+` and `%XX`).
    pub query: Vec<(String, String)>,
    /// The body (empty without `Content-Length`).
    pub body: Vec<u8>,
}

impl Request {
    /// The value of query parameter `key`.
    pub fn param(&self, key: &str) -> Option<&str> {
        self.query
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }
}

/// A response: status, content type, body.
#[derive(Debug)]
pub struct Response {
    /// HTTP status code.
    pub status: u16,
    /// `Content-Type`.
    pub content_type: &'static str,
    /// The body.
    pub body: Vec<u8>,
}

impl Response {
    /// 200 with a JSON body.
    pub fn json(v: &serde_json::Value) -> Response {
        Response {
            status: 200,
            content_type: "application/json",
            body: v.to_string().into_bytes(),
        }
    }
    /// 200 with any body.
    pub fn bytes(content_type: &'static str, body: Vec<u8>) -> Response {
        Response {
            status: 200,
            content_type,
            body,
        }
    }
}

/// A fault answered with `status` and `{"error": message}`.
#[derive(Debug, Clone)]
pub struct HttpError {
    /// 4xx for the client's fault, 5xx for ours.
    pub status: u16,
    /// What is wrong, naming the field, file or limit.
    pub message: String,
}

impl HttpError {
    /// 400 Bad Request.
    pub fn bad(message: impl Into<String>) -> HttpError {
        HttpError {
            status: 400,
            message: message.into(),
        }
    }
    /// Any status.
    pub fn new(status: u16, message: impl Into<String>) -> HttpError {
        HttpError {
            status,
            message: message.into(),
        }
    }
    /// The JSON error response.
    pub fn response(&self) -> Response {
        Response {
            status: self.status,
            content_type: "application/json",
            body: serde_json::json!({ "error": self.message })
                .to_string()
                .into_bytes(),
        }
    }
}

fn reason(status: u16) -> &'static str {
    match status {
        200 => "OK",
        400 => "Bad Request",
        404 => "Not Found",
        405 => "Method Not Allowed",
        409 => "Conflict",
        411 => "Length Required",
        413 => "Payload Too Large",
        422 => "Unprocessable Entity",
        431 => "Request Header Fields Too Large",
        _ => "Error",
    }
}

fn decode(s: &str) -> String {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        match b[i] {
            b'+' => out.push(b' '),
            b'%' if i + 2 < b.len() => {
                match u8::from_str_radix(s.get(i + 1..i + 3).unwrap_or(""), 16) {
                    Ok(v) => {
                        out.push(v);
                        i += 2;
                    }
                    Err(_) => out.push(b'%'),
                }
            }
            c => out.push(c),
        }
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// Reads one line (without its CRLF), at most [`MAX_LINE`] bytes; `what` names it in errors.
fn line(r: &mut impl BufRead, what: &str) -> Result<String, HttpError> {
    let mut buf = Vec::new();
    let n = r
        .take(MAX_LINE as u64 + 1)
        .read_until(b'\n', &mut buf)
        .map_err(|e| HttpError::bad(format!("reading the {what}: {e}")))?;
    if n > MAX_LINE {
        return Err(HttpError::new(
            431,
            format!("the {what} is longer than {MAX_LINE} bytes"),
        ));
    }
    if !buf.ends_with(b"\n") {
        return Err(HttpError::bad(format!(
            "the {what} ended before its line end"
        )));
    }
    while buf.last().is_some_and(|c| *c == b'\n' || *c == b'\r') {
        buf.pop();
    }
    String::from_utf8(buf).map_err(|_| HttpError::bad(format!("the {what} is not UTF-8")))
}

/// Parses one request from `r`.
pub fn read_request(r: &mut impl BufRead) -> Result<Request, HttpError> {
    let first = line(r, "request line")?;
    let mut parts = first.split(' ');
    let (method, target, version) = match (parts.next(), parts.next(), parts.next(), parts.next()) {
        (Some(m), Some(t), Some(v), None) if !m.is_empty() && t.starts_with('/') => (m, t, v),
        _ => {
            return Err(HttpError::bad(format!(
                "request line `{}` is not `METHOD /path HTTP/1.1`",
                first.chars().take(80).collect::<String>()
            )))
        }
    };
    if !version.starts_with("HTTP/1.") {
        return Err(HttpError::bad(format!("unsupported protocol `{version}`")));
    }
    let mut length = None;
    for i in 0.. {
        let h = line(r, "header line")?;
        if h.is_empty() {
            break;
        }
        if i >= MAX_HEADERS {
            return Err(HttpError::new(
                431,
                format!("more than {MAX_HEADERS} headers"),
            ));
        }
        let (name, value) = h
            .split_once(':')
            .ok_or_else(|| HttpError::bad(format!("header `{h}` has no `:`")))?;
        let name = name.trim().to_ascii_lowercase();
        let value = value.trim();
        if name == "content-length" {
            let n: usize = value.parse().map_err(|_| {
                HttpError::bad(format!("Content-Length `{value}` is not a byte count"))
            })?;
            length = Some(n);
        } else if name == "transfer-encoding" {
            return Err(HttpError::new(
                411,
                "Transfer-Encoding is not supported; send a Content-Length",
            ));
        }
    }
    let n = length.unwrap_or(0);
    if n > MAX_BODY {
        return Err(HttpError::new(
            413,
            format!("the body is {n} bytes; the limit is {MAX_BODY}"),
        ));
    }
    let mut body = vec![0u8; n];
    r.read_exact(&mut body)
        .map_err(|e| HttpError::bad(format!("the body ended before Content-Length {n}: {e}")))?;
    let (path, q) = target.split_once('?').unwrap_or((target, ""));
    let query = q
        .split('&')
        .filter(|s| !s.is_empty())
        .map(|kv| {
            let (k, v) = kv.split_once('=').unwrap_or((kv, ""));
            (decode(k), decode(v))
        })
        .collect();
    Ok(Request {
        method: method.to_string(),
        path: decode(path),
        query,
        body,
    })
}

/// Writes `resp` and closes the exchange.
pub fn write_response(stream: &mut impl Write, resp: &Response) -> std::io::Result<()> {
    let head = format!(
        "HTTP/1.1 {} {}\r\nContent-Type: {}\r\nContent-Length: {}\r\nCache-Control: no-store\r\nConnection: close\r\n\r\n",
        resp.status,
        reason(resp.status),
        resp.content_type,
        resp.body.len()
    );
    stream.write_all(head.as_bytes())?;
    stream.write_all(&resp.body)?;
    stream.flush()
}

/// Serves one connection with `handle`: reads the request, answers, closes. A request that
/// cannot be read is answered with its error; a panicking handler with a 500 naming the path.
pub fn serve_connection(
    stream: TcpStream,
    handle: &(dyn Fn(&Request) -> Result<Response, HttpError> + Sync),
) {
    let _ = stream.set_read_timeout(Some(Duration::from_secs(30)));
    let _ = stream.set_write_timeout(Some(Duration::from_secs(30)));
    let mut writer = match stream.try_clone() {
        Ok(w) => w,
        Err(_) => return,
    };
    let mut reader = BufReader::new(stream);
    let resp = match read_request(&mut reader) {
        Ok(req) => {
            let out = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| handle(&req)));
            match out {
                Ok(Ok(r)) => r,
                Ok(Err(e)) => e.response(),
                Err(_) => HttpError::new(500, format!("internal error while serving {}", req.path))
                    .response(),
            }
        }
        Err(e) => e.response(),
    };
    let _ = write_response(&mut writer, &resp);
}
