//! A request body as a JSON object read field by field, so that every fault names its field:
//! a missing or unknown key, a value of the wrong type or out of range.

use serde_json::{Map, Value};

use super::http::{HttpError, Request};

/// The body's object and what to call it in messages (`POST /api/paint`).
pub struct Body {
    what: String,
    map: Map<String, Value>,
}

impl Body {
    /// Parses `req`'s body as a JSON object; only the keys in `allowed` may appear. An empty
    /// body is an empty object when `empty_ok`.
    pub fn parse(req: &Request, allowed: &[&str], empty_ok: bool) -> Result<Body, HttpError> {
        let what = format!("{} {}", req.method, req.path);
        if req.body.is_empty() && empty_ok {
            return Ok(Body {
                what,
                map: Map::new(),
            });
        }
        if req.body.is_empty() {
            return Err(HttpError::bad(format!(
                "{what}: the body is empty; send a JSON object"
            )));
        }
        let v: Value = serde_json::from_slice(&req.body)
            .map_err(|e| HttpError::bad(format!("{what}: body is not JSON: {e}")))?;
        Body::of(what, v, allowed)
    }

    /// A nested object `v` under the name `what`.
    pub fn of(what: String, v: Value, allowed: &[&str]) -> Result<Body, HttpError> {
        let Value::Object(map) = v else {
            return Err(HttpError::bad(format!(
                "{what}: body must be a JSON object"
            )));
        };
        if let Some(k) = map.keys().find(|k| !allowed.contains(&k.as_str())) {
            return Err(HttpError::bad(format!(
                "{what}: unknown field `{k}` (expected one of {})",
                allowed.join(", ")
            )));
        }
        Ok(Body { what, map })
    }

    fn bad(&self, key: &str, want: &str, got: &Value) -> HttpError {
        let mut g = got.to_string();
        g.truncate(60);
        HttpError::bad(format!("{}: `{key}` must be {want}, not {g}", self.what))
    }

    fn missing(&self, key: &str) -> HttpError {
        HttpError::bad(format!("{}: missing field `{key}`", self.what))
    }

    /// An optional non-negative integer below 2³².
    pub fn u32_opt(&self, key: &str) -> Result<Option<u32>, HttpError> {
        match self.map.get(key) {
            None | Some(Value::Null) => Ok(None),
            Some(v) => v
                .as_u64()
                .and_then(|n| u32::try_from(n).ok())
                .map(Some)
                .ok_or_else(|| self.bad(key, "a non-negative whole number", v)),
        }
    }

    /// An optional whole number.
    pub fn usize_opt(&self, key: &str) -> Result<Option<usize>, HttpError> {
        Ok(self.u32_opt(key)?.map(|n| n as usize))
    }

    /// A finite number.
    pub fn f64(&self, key: &str) -> Result<f64, HttpError> {
        let v = self.map.get(key).ok_or_else(|| self.missing(key))?;
        v.as_f64()
            .filter(|x| x.is_finite())
            .ok_or_else(|| self.bad(key, "a number", v))
    }

    /// An optional string.
    pub fn str_opt(&self, key: &str) -> Result<Option<&str>, HttpError> {
        match self.map.get(key) {
            None | Some(Value::Null) => Ok(None),
            Some(Value::String(s)) => Ok(Some(s)),
            Some(v) => Err(self.bad(key, "a string", v)),
        }
    }

    /// A string.
    pub fn str(&self, key: &str) -> Result<&str, HttpError> {
        self.str_opt(key)?.ok_or_else(|| self.missing(key))
    }

    /// An optional array of `N` numbers.
    pub fn array_opt<const N: usize>(&self, key: &str) -> Result<Option<[f64; N]>, HttpError> {
        let Some(v) = self.map.get(key) else {
            return Ok(None);
        };
        let want = format!("an array of {N} numbers");
        let a = v.as_array().ok_or_else(|| self.bad(key, &want, v))?;
        if a.len() != N {
            return Err(self.bad(key, &want, v));
        }
        let mut out = [0.0; N];
        for (o, x) in out.iter_mut().zip(a) {
            *o = x
                .as_f64()
                .filter(|x| x.is_finite())
                .ok_or_else(|| self.bad(key, &want, v))?;
        }
        Ok(Some(out))
    }

    /// A nested object (required), with its own allowed keys.
    pub fn object(&self, key: &str, allowed: &[&str]) -> Result<Body, HttpError> {
        let v = self.map.get(key).ok_or_else(|| self.missing(key))?;
        Body::of(format!("{} `{key}`", self.what), v.clone(), allowed)
    }
}
