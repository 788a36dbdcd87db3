//! Name maps: ordered rules that turn an upstream checkpoint's tensor names (torch-hub DINOv2,
//! WiLoR's Lightning checkpoint, JointTransformer's, …) into the names hopgpu's loaders read,
//! with the transposes and splits the layouts need. The file format is documented in
//! `weights-format/NAMEMAP.md`; the maps hopgpu ships are in `weights-format/maps/` and are
//! embedded here ([`NameMap::builtin`]).
//!
//! A map is a JSON object `{"format": "hopgpu name map v1", "name": …, "rules": [...]}`. Each
//! rule has a pattern (`match`) and one action:
//!
//! | action | effect |
//! | --- | --- |
//! | `"to": T` (+ optional `"transpose": [a, b]`) | rename (swapping dims a and b), dtype kept |
//! | `"split": {"dim": d, "into": [T, …], "sizes": [...]}` | cut along `d` into named parts (equal parts unless `sizes`) |
//! | `"rewrite": T` | rename and go on matching with the *following* rules |
//! | `"drop": why` | leave the tensor out on purpose (reported as dropped, not a problem) |
//! | `"unsupported": why` | the tensor has no hopgpu counterpart: reported as a problem with `why` |
//! | `"include": builtin` (+ `from_prefix`, `to_prefix`) | the rules of a built-in map, its patterns under `from_prefix` and its outputs under `to_prefix` |
//!
//! Patterns and targets are literal text with captures: `{n}` (any name) matches a decimal
//! integer of 1–9 digits (all the digits in a row), `{*}` (at most once) any non-empty text;
//! a target reuses them. The
//! first rule that matches a name decides (after `rewrite`s). Nothing is executed, and every
//! size is bounded ([`MAX_RULES`], [`MAX_SPLIT_PARTS`], …).
//!
//! [`NameMap::map`] applies a map to a [`WeightStore`] and returns a [`Mapping`]: the store under
//! hopgpu names and a [`MapReport`] listing *every* unmapped, unsupported or mis-shaped upstream
//! tensor and, once [`Mapping::expect`] is given the target's tensor specs, every hopgpu tensor
//! left missing, unexpected or of the wrong shape. [`Mapping::into_store`] fails with all of
//! them in one [`Error::Weights`].

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::Path;

use serde::Deserialize;

use crate::error::{Error, Result};
use crate::nn::{HostTensor, WeightStore};

/// The `format` string of a name-map file.
pub const FORMAT: &str = "hopgpu name map v1";
/// Largest map file read.
pub const MAX_MAP_FILE_BYTES: u64 = 1 << 20;
/// Most rules in a map, includes expanded.
pub const MAX_RULES: usize = 4096;
/// Longest pattern, target or tensor name (in bytes).
pub const MAX_NAME_LEN: usize = 1024;
/// Most captures in one pattern.
pub const MAX_CAPTURES: usize = 8;
/// Most parts of one split.
pub const MAX_SPLIT_PARTS: usize = 64;
/// Highest dimension index a split or transpose may name.
pub const MAX_DIM: usize = 8;
/// Most digits an integer capture matches.
const MAX_INT_DIGITS: usize = 9;

/// The maps shipped with hopgpu (`weights-format/maps/<name>.json`).
const BUILTIN: [(&str, &str); 4] = [
    (
        "dinov2-hub",
        include_str!("../../weights-format/maps/dinov2-hub.json"),
    ),
    (
        "wilor-hopformer",
        include_str!("../../weights-format/maps/wilor-hopformer.json"),
    ),
    (
        "wilor",
        include_str!("../../weights-format/maps/wilor.json"),
    ),
    (
        "jointtransformer-hopformer",
        include_str!("../../weights-format/maps/jointtransformer-hopformer.json"),
    ),
];

/// One piece of a pattern.
#[derive(Clone, Debug, PartialEq)]
enum Token {
    Lit(String),
    /// An integer capture, by its slot in [`Pattern::captures`].
    Int(usize),
    /// The one `{*}` capture, by its slot.
    Rest(usize),
}

/// A compiled `match` pattern.
#[derive(Clone, Debug)]
struct Pattern {
    text: String,
    tokens: Vec<Token>,
    /// Capture names in slot order (`*` for the rest capture).
    captures: Vec<String>,
}

/// A compiled target: literal text and captures by slot.
#[derive(Clone, Debug)]
struct Template {
    text: String,
    parts: Vec<TPart>,
}

#[derive(Clone, Debug)]
enum TPart {
    Lit(String),
    Cap(usize),
}

#[derive(Clone, Debug)]
enum Action {
    Rename {
        to: Template,
        transpose: Option<[usize; 2]>,
    },
    Split {
        dim: usize,
        into: Vec<Template>,
        sizes: Option<Vec<usize>>,
    },
    Rewrite(Template),
    Drop(String),
    Unsupported(String),
}

#[derive(Clone, Debug)]
struct Rule {
    /// Where the rule was written, e.g. `dinov2-hub rule 3` or `my.json rule 12`.
    origin: String,
    pattern: Pattern,
    action: Action,
}

/// A parsed, validated name map.
#[derive(Clone, Debug)]
pub struct NameMap {
    name: String,
    source: String,
    description: String,
    rules: Vec<Rule>,
}

/// The rule objects as written (unknown keys refused).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RuleFile {
    #[serde(rename = "match")]
    pattern: Option<String>,
    to: Option<String>,
    transpose: Option<[usize; 2]>,
    split: Option<SplitFile>,
    rewrite: Option<String>,
    drop: Option<String>,
    unsupported: Option<String>,
    include: Option<String>,
    from_prefix: Option<String>,
    to_prefix: Option<String>,
    /// Free text for readers of the file.
    #[serde(rename = "note")]
    _note: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SplitFile {
    dim: usize,
    into: Vec<String>,
    sizes: Option<Vec<usize>>,
}

fn is_ident(s: &str) -> bool {
    let mut c = s.chars();
    matches!(c.next(), Some(f) if f.is_ascii_lowercase() || f == '_')
        && c.all(|ch| ch.is_ascii_lowercase() || ch.is_ascii_digit() || ch == '_')
}

/// Splits `{…}` placeholders from literal text: `(literal, Some(capture name))` pieces.
fn pieces(text: &str) -> std::result::Result<Vec<(String, Option<String>)>, String> {
    let mut out = Vec::new();
    let mut rest = text;
    while let Some(open) = rest.find(['{', '}']) {
        if rest.as_bytes()[open] == b'}' {
            return Err(format!("`{text}`: `}}` without `{{`"));
        }
        let lit = rest[..open].to_string();
        let after = &rest[open + 1..];
        let close = after
            .find('}')
            .ok_or_else(|| format!("`{text}`: `{{` without `}}`"))?;
        let name = &after[..close];
        if name != "*" && !is_ident(name) {
            return Err(format!(
                "`{text}`: capture `{{{name}}}` is neither `{{*}}` nor a lower-case name"
            ));
        }
        out.push((lit, Some(name.to_string())));
        rest = &after[close + 1..];
    }
    out.push((rest.to_string(), None));
    Ok(out)
}

fn check_len(what: &str, text: &str) -> std::result::Result<(), String> {
    if text.is_empty() {
        Err(format!("{what} is empty"))
    } else if text.len() > MAX_NAME_LEN {
        Err(format!("{what} is longer than {MAX_NAME_LEN} bytes"))
    } else {
        Ok(())
    }
}

impl Pattern {
    fn parse(text: &str) -> std::result::Result<Pattern, String> {
        check_len("the pattern", text)?;
        let mut tokens = Vec::new();
        let mut captures: Vec<String> = Vec::new();
        for (lit, cap) in pieces(text)? {
            if !lit.is_empty() {
                tokens.push(Token::Lit(lit));
            }
            let Some(cap) = cap else { continue };
            if captures.contains(&cap) {
                return Err(format!("`{text}`: capture `{{{cap}}}` appears twice"));
            }
            if matches!(tokens.last(), Some(Token::Int(_) | Token::Rest(_))) {
                return Err(format!(
                    "`{text}`: two captures side by side (put literal text between them)"
                ));
            }
            let slot = captures.len();
            tokens.push(if cap == "*" {
                Token::Rest(slot)
            } else {
                Token::Int(slot)
            });
            captures.push(cap);
        }
        if captures.len() > MAX_CAPTURES {
            return Err(format!("`{text}`: more than {MAX_CAPTURES} captures"));
        }
        Ok(Pattern {
            text: text.to_string(),
            tokens,
            captures,
        })
    }

    /// The capture values when `name` matches the whole pattern.
    fn matches<'n>(&self, name: &'n str) -> Option<Vec<&'n str>> {
        let mut caps = vec![""; self.captures.len()];
        if match_from(&self.tokens, name, 0, &mut caps) {
            Some(caps)
        } else {
            None
        }
    }

    fn prefixed(&self, prefix: &str) -> Pattern {
        let mut tokens = self.tokens.clone();
        if !prefix.is_empty() {
            match tokens.first_mut() {
                Some(Token::Lit(l)) => l.insert_str(0, prefix),
                _ => tokens.insert(0, Token::Lit(prefix.to_string())),
            }
        }
        Pattern {
            text: format!("{prefix}{}", self.text),
            tokens,
            captures: self.captures.clone(),
        }
    }
}

/// Match of `tokens` against `name[pos..]`. Integer captures are possessive and there is at
/// most one `{*}`, so the only backtracking is over where `{*}` ends: at most
/// [`MAX_NAME_LEN`] tries of the rest of the pattern (longer names are never matched).
fn match_from<'n>(tokens: &[Token], name: &'n str, pos: usize, caps: &mut [&'n str]) -> bool {
    let rest = &name[pos..];
    match tokens.split_first() {
        None => rest.is_empty(),
        Some((Token::Lit(l), more)) => {
            rest.starts_with(l.as_str()) && match_from(more, name, pos + l.len(), caps)
        }
        Some((Token::Int(slot), more)) => {
            // Possessive: the capture takes every digit in a row (no backtracking into it).
            let digits = rest
                .bytes()
                .take(MAX_INT_DIGITS + 1)
                .take_while(u8::is_ascii_digit)
                .count();
            if digits == 0 || digits > MAX_INT_DIGITS {
                return false;
            }
            caps[*slot] = &rest[..digits];
            match_from(more, name, pos + digits, caps)
        }
        Some((Token::Rest(slot), more)) => {
            // Every non-empty prefix of the rest, ending on a character boundary.
            (1..=rest.len()).rev().any(|k| {
                rest.is_char_boundary(k) && {
                    caps[*slot] = &rest[..k];
                    match_from(more, name, pos + k, caps)
                }
            })
        }
    }
}

impl Template {
    fn parse(text: &str, pattern: &Pattern) -> std::result::Result<Template, String> {
        check_len("the target", text)?;
        let mut parts = Vec::new();
        for (lit, cap) in pieces(text)? {
            if !lit.is_empty() {
                parts.push(TPart::Lit(lit));
            }
            if let Some(cap) = cap {
                let slot = pattern
                    .captures
                    .iter()
                    .position(|c| *c == cap)
                    .ok_or_else(|| {
                        format!(
                            "target `{text}` uses `{{{cap}}}`, which pattern `{}` does not capture",
                            pattern.text
                        )
                    })?;
                parts.push(TPart::Cap(slot));
            }
        }
        Ok(Template {
            text: text.to_string(),
            parts,
        })
    }

    fn fill(&self, caps: &[&str]) -> String {
        let mut s = String::new();
        for p in &self.parts {
            match p {
                TPart::Lit(l) => s.push_str(l),
                TPart::Cap(i) => s.push_str(caps.get(*i).copied().unwrap_or("")),
            }
        }
        s
    }

    fn prefixed(&self, prefix: &str) -> Template {
        let mut parts = self.parts.clone();
        if !prefix.is_empty() {
            parts.insert(0, TPart::Lit(prefix.to_string()));
        }
        Template {
            text: format!("{prefix}{}", self.text),
            parts,
        }
    }
}

impl Rule {
    /// The rule with its patterns (and rewrite outputs, which are matched again) under
    /// `from` and its outputs under `to`.
    fn prefixed(&self, from: &str, to: &str, origin: String) -> Rule {
        let action = match &self.action {
            Action::Rename { to: t, transpose } => Action::Rename {
                to: t.prefixed(to),
                transpose: *transpose,
            },
            Action::Split { dim, into, sizes } => Action::Split {
                dim: *dim,
                into: into.iter().map(|t| t.prefixed(to)).collect(),
                sizes: sizes.clone(),
            },
            Action::Rewrite(t) => Action::Rewrite(t.prefixed(from)),
            other => other.clone(),
        };
        Rule {
            origin,
            pattern: self.pattern.prefixed(from),
            action,
        }
    }
}

/// Compiles one rule object; `Ok(None)` for an include (expanded by the caller).
fn compile_rule(r: &RuleFile) -> std::result::Result<Option<(Pattern, Action)>, String> {
    let actions = [
        r.to.is_some(),
        r.split.is_some(),
        r.rewrite.is_some(),
        r.drop.is_some(),
        r.unsupported.is_some(),
        r.include.is_some(),
    ]
    .iter()
    .filter(|a| **a)
    .count();
    if actions != 1 {
        return Err(format!(
            "needs exactly one of `to`, `split`, `rewrite`, `drop`, `unsupported`, `include` \
             (has {actions})"
        ));
    }
    if r.transpose.is_some() && r.to.is_none() {
        return Err("`transpose` goes only with `to`".into());
    }
    if r.include.is_some() {
        if r.pattern.is_some() {
            return Err("an `include` has no `match` (use `from_prefix`)".into());
        }
        return Ok(None);
    }
    if r.from_prefix.is_some() || r.to_prefix.is_some() {
        return Err("`from_prefix` and `to_prefix` go only with `include`".into());
    }
    let text = r.pattern.as_deref().ok_or("has no `match` pattern")?;
    let pattern = Pattern::parse(text)?;
    let action = if let Some(to) = &r.to {
        if let Some([a, b]) = r.transpose {
            if a == b || a > MAX_DIM || b > MAX_DIM {
                return Err(format!(
                    "`transpose` [{a}, {b}] must name two different dimensions ≤ {MAX_DIM}"
                ));
            }
        }
        Action::Rename {
            to: Template::parse(to, &pattern)?,
            transpose: r.transpose,
        }
    } else if let Some(s) = &r.split {
        if s.dim > MAX_DIM {
            return Err(format!("split `dim` {} is over {MAX_DIM}", s.dim));
        }
        if s.into.len() < 2 || s.into.len() > MAX_SPLIT_PARTS {
            return Err(format!(
                "split `into` has {} name(s); it needs 2 to {MAX_SPLIT_PARTS}",
                s.into.len()
            ));
        }
        let mut seen = BTreeSet::new();
        for n in &s.into {
            if !seen.insert(n.as_str()) {
                return Err(format!("split `into` names `{n}` twice"));
            }
        }
        if let Some(sizes) = &s.sizes {
            if sizes.len() != s.into.len() || sizes.contains(&0) {
                return Err(format!(
                    "split `sizes` {sizes:?} must give one positive size per name of `into` ({})",
                    s.into.len()
                ));
            }
        }
        Action::Split {
            dim: s.dim,
            into: s
                .into
                .iter()
                .map(|t| Template::parse(t, &pattern))
                .collect::<std::result::Result<_, _>>()?,
            sizes: s.sizes.clone(),
        }
    } else if let Some(t) = &r.rewrite {
        Action::Rewrite(Template::parse(t, &pattern)?)
    } else if let Some(why) = &r.drop {
        Action::Drop(why.clone())
    } else {
        Action::Unsupported(r.unsupported.clone().unwrap_or_default())
    };
    Ok(Some((pattern, action)))
}

fn check_prefix(what: &str, p: &str) -> std::result::Result<(), String> {
    if p.contains(['{', '}']) {
        Err(format!(
            "`{what}` `{p}` holds a brace; prefixes are literal"
        ))
    } else if p.len() > MAX_NAME_LEN {
        Err(format!("`{what}` is longer than {MAX_NAME_LEN} bytes"))
    } else {
        Ok(())
    }
}

impl NameMap {
    /// The names of the built-in maps.
    pub fn builtin_names() -> Vec<&'static str> {
        BUILTIN.iter().map(|(n, _)| *n).collect()
    }

    /// A map shipped with hopgpu: `dinov2-hub`, `wilor-hopformer`, `wilor`,
    /// `jointtransformer-hopformer` (see `weights-format/NAMEMAP.md`).
    pub fn builtin(name: &str) -> Result<NameMap> {
        let (_, text) = BUILTIN.iter().find(|(n, _)| *n == name).ok_or_else(|| {
            Error::Invalid(format!(
                "no built-in name map `{name}` (built-in: {})",
                Self::builtin_names().join(", ")
            ))
        })?;
        Self::parse_inner(&format!("built-in name map `{name}`"), text, true)
    }

    /// A built-in map by name, else a map file at that path.
    pub fn resolve(name_or_path: &str) -> Result<NameMap> {
        if BUILTIN.iter().any(|(n, _)| *n == name_or_path) {
            Self::builtin(name_or_path)
        } else if Path::new(name_or_path).exists() {
            Self::open(name_or_path)
        } else {
            Err(Error::Invalid(format!(
                "`{name_or_path}` is neither a built-in name map ({}) nor a file",
                Self::builtin_names().join(", ")
            )))
        }
    }

    /// Reads a map file (at most [`MAX_MAP_FILE_BYTES`]).
    pub fn open(path: impl AsRef<Path>) -> Result<NameMap> {
        let path = path.as_ref();
        let bytes = crate::io::read_file(path, MAX_MAP_FILE_BYTES)?;
        let source = path.display().to_string();
        let text = std::str::from_utf8(&bytes)
            .map_err(|_| Error::format(&source, "a name map must be UTF-8 JSON"))?;
        Self::parse(&source, text)
    }

    /// Parses map JSON; `source` names it in errors. Every bad rule is reported at once
    /// (`Error::Format` naming the source and each rule by number and pattern).
    pub fn parse(source: &str, text: &str) -> Result<NameMap> {
        Self::parse_inner(source, text, true)
    }

    fn parse_inner(source: &str, text: &str, allow_include: bool) -> Result<NameMap> {
        let fail = |problems: Vec<String>| {
            Error::format(
                source,
                format!(
                    "bad name map ({} problem(s)):\n  - {}",
                    problems.len(),
                    problems.join("\n  - ")
                ),
            )
        };
        let value: serde_json::Value = serde_json::from_str(text)
            .map_err(|e| Error::format(source, format!("not valid JSON: {e}")))?;
        let obj = value
            .as_object()
            .ok_or_else(|| fail(vec!["the top level must be a JSON object".into()]))?;
        let mut problems = Vec::new();
        for k in obj.keys() {
            if !matches!(k.as_str(), "format" | "name" | "description" | "rules") {
                problems.push(format!("unknown top-level key `{k}`"));
            }
        }
        match obj.get("format").and_then(|f| f.as_str()) {
            Some(FORMAT) => {}
            Some(other) => problems.push(format!("`format` is `{other}`, not `{FORMAT}`")),
            None => problems.push(format!("`format` must be the string `{FORMAT}`")),
        }
        let name = match obj.get("name").and_then(|n| n.as_str()) {
            Some(n) if !n.is_empty() && n.len() <= MAX_NAME_LEN => n.to_string(),
            _ => {
                problems.push("`name` must be a non-empty string".into());
                String::new()
            }
        };
        let description = match obj.get("description") {
            None => String::new(),
            Some(serde_json::Value::String(s)) => s.clone(),
            Some(_) => {
                problems.push("`description` must be a string".into());
                String::new()
            }
        };
        let raw_rules = match obj.get("rules").and_then(|r| r.as_array()) {
            Some(r) if r.len() <= MAX_RULES => r.as_slice(),
            Some(r) => {
                problems.push(format!("{} rules, over the limit of {MAX_RULES}", r.len()));
                &[]
            }
            None => {
                problems.push("`rules` must be an array".into());
                &[]
            }
        };
        let mut rules: Vec<Rule> = Vec::new();
        let mut seen: HashMap<String, String> = HashMap::new();
        for (i, raw) in raw_rules.iter().enumerate() {
            let origin = format!("rule {}", i + 1);
            let label = match raw.get("match").and_then(|m| m.as_str()) {
                Some(m) => format!("{origin} (`{m}`)"),
                None => origin.clone(),
            };
            let r: RuleFile = match serde_json::from_value(raw.clone()) {
                Ok(r) => r,
                Err(e) => {
                    problems.push(format!("{label}: {e}"));
                    continue;
                }
            };
            let compiled = match compile_rule(&r) {
                Ok(c) => c,
                Err(e) => {
                    problems.push(format!("{label}: {e}"));
                    continue;
                }
            };
            let new_rules: Vec<Rule> = match compiled {
                Some((pattern, action)) => vec![Rule {
                    origin: format!("{name} {origin}"),
                    pattern,
                    action,
                }],
                None => {
                    let inc = r.include.as_deref().unwrap_or_default();
                    let from = r.from_prefix.as_deref().unwrap_or("");
                    let to = r.to_prefix.as_deref().unwrap_or("");
                    if let Err(e) =
                        check_prefix("from_prefix", from).and(check_prefix("to_prefix", to))
                    {
                        problems.push(format!("{label}: {e}"));
                        continue;
                    }
                    if !allow_include {
                        problems.push(format!(
                            "{label}: a built-in map included by another map cannot include"
                        ));
                        continue;
                    }
                    let Some((_, text)) = BUILTIN.iter().find(|(n, _)| *n == inc) else {
                        problems.push(format!(
                            "{label}: `include` names `{inc}`, not a built-in map ({})",
                            Self::builtin_names().join(", ")
                        ));
                        continue;
                    };
                    match Self::parse_inner(&format!("built-in name map `{inc}`"), text, false) {
                        Ok(m) => m
                            .rules
                            .iter()
                            .map(|sub| {
                                sub.prefixed(
                                    from,
                                    to,
                                    format!("{} (included by {name} {origin})", sub.origin),
                                )
                            })
                            .collect(),
                        Err(e) => {
                            problems.push(format!("{label}: {e}"));
                            continue;
                        }
                    }
                }
            };
            for rule in new_rules {
                if let Some(first) = seen.get(&rule.pattern.text) {
                    problems.push(format!(
                        "{} repeats the pattern `{}` of {first}, so it can never match",
                        rule.origin, rule.pattern.text
                    ));
                    continue;
                }
                seen.insert(rule.pattern.text.clone(), rule.origin.clone());
                rules.push(rule);
            }
            if rules.len() > MAX_RULES {
                problems.push(format!(
                    "more than {MAX_RULES} rules once includes are expanded"
                ));
                break;
            }
        }
        if !problems.is_empty() {
            return Err(fail(problems));
        }
        Ok(NameMap {
            name,
            source: source.to_string(),
            description,
            rules,
        })
    }

    /// The map's `name`.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Where the map came from (a path, or `built-in name map `…``).
    pub fn source(&self) -> &str {
        &self.source
    }

    /// The map's `description` (empty when it has none).
    pub fn description(&self) -> &str {
        &self.description
    }

    /// Number of rules, includes expanded.
    pub fn len(&self) -> usize {
        self.rules.len()
    }

    /// Whether the map has no rule (every tensor would be unmapped).
    pub fn is_empty(&self) -> bool {
        self.rules.is_empty()
    }

    /// The same map with every pattern under `from` and every output under `to` (e.g.
    /// `dinov2-hub` with `to = "object_backbone."` for a HOPformer file). Prefixes are literal.
    pub fn prefixed(&self, from: &str, to: &str) -> Result<NameMap> {
        check_prefix("from", from)
            .and(check_prefix("to", to))
            .map_err(|e| Error::Invalid(format!("name map `{}`: {e}", self.name)))?;
        Ok(NameMap {
            name: format!("{} ({from:?} → {to:?})", self.name),
            source: self.source.clone(),
            description: self.description.clone(),
            rules: self
                .rules
                .iter()
                .map(|r| r.prefixed(from, to, r.origin.clone()))
                .collect(),
        })
    }

    /// The first rule deciding `name` (after rewrites), with the name it sees and the
    /// captures; `None` when no rule matches.
    fn decide<'m>(&'m self, name: &str) -> Option<(&'m Rule, String, Vec<String>)> {
        let mut cur = name.to_string();
        let mut start = 0;
        while start < self.rules.len() && cur.len() <= MAX_NAME_LEN {
            let hit = self.rules[start..]
                .iter()
                .enumerate()
                .find_map(|(k, r)| r.pattern.matches(&cur).map(|c| (start + k, r, c)));
            let (i, rule, caps) = hit?;
            let caps: Vec<String> = caps.into_iter().map(String::from).collect();
            match &rule.action {
                Action::Rewrite(t) => {
                    let refs: Vec<&str> = caps.iter().map(String::as_str).collect();
                    cur = t.fill(&refs);
                    start = i + 1;
                }
                _ => return Some((rule, cur, caps)),
            }
        }
        None
    }

    /// Whether the map drops `name` on purpose (a `drop` rule decides it). Used to leave such
    /// tensors out of a torch checkpoint before its dtypes are checked.
    pub fn drops(&self, name: &str) -> bool {
        matches!(self.decide(name), Some((r, _, _)) if matches!(r.action, Action::Drop(_)))
    }

    /// Applies the map to every tensor of `store` (moved, not copied, where no transpose or
    /// split is needed; dtypes kept). Never fails: every problem goes into the report.
    pub fn map(&self, store: WeightStore) -> Mapping {
        let (source, tensors, mut metadata) = store.into_parts();
        let mut report = MapReport {
            source: source.clone(),
            map: self.source.clone(),
            ..MapReport::default()
        };
        let mut names: Vec<String> = tensors.keys().cloned().collect();
        names.sort();
        let mut tensors = tensors;
        // output name → (upstream name, rule origin, tensor)
        let mut out: BTreeMap<String, (String, String, HostTensor)> = BTreeMap::new();
        for name in names {
            let Some(t) = tensors.remove(&name) else {
                continue;
            };
            if name.len() > MAX_NAME_LEN {
                let short: String = name.chars().take(64).collect();
                report.invalid.push(format!(
                    "`{short}…` ({} bytes): names longer than {MAX_NAME_LEN} bytes are not matched",
                    name.len()
                ));
                continue;
            }
            let Some((rule, seen_as, caps)) = self.decide(&name) else {
                report.unmapped.push(name);
                continue;
            };
            let refs: Vec<&str> = caps.iter().map(String::as_str).collect();
            let reshapes = matches!(
                rule.action,
                Action::Split { .. }
                    | Action::Rename {
                        transpose: Some(_),
                        ..
                    }
            );
            let consistent = t
                .shape
                .iter()
                .try_fold(t.dtype.size(), |n, d| n.checked_mul(*d))
                == Some(t.bytes.len());
            if reshapes && !consistent {
                report.invalid.push(format!(
                    "`{name}` holds {} bytes, not shape {:?} × {} bytes ({})",
                    t.bytes.len(),
                    t.shape,
                    t.dtype.size(),
                    rule.origin
                ));
                continue;
            }
            let via = if seen_as == name {
                String::new()
            } else {
                format!(" (rewritten to `{seen_as}`)")
            };
            let produced: Vec<(String, HostTensor)> = match &rule.action {
                Action::Drop(why) => {
                    report.dropped.push((name, why.clone()));
                    continue;
                }
                Action::Unsupported(why) => {
                    report
                        .unsupported
                        .push((name.clone(), format!("{}: {why}", rule.origin)));
                    continue;
                }
                Action::Rewrite(_) => continue, // decide() never stops on a rewrite
                Action::Rename { to, transpose } => {
                    let target = to.fill(&refs);
                    match transpose {
                        None => vec![(target, t)],
                        Some([a, b]) => match transposed(&t, *a, *b) {
                            Some(tt) => vec![(target, tt)],
                            None => {
                                report.invalid.push(format!(
                                    "`{name}`{via} has shape {:?}; {} transposes dims {a} and {b}, \
                                     which it does not have",
                                    t.shape, rule.origin
                                ));
                                continue;
                            }
                        },
                    }
                }
                Action::Split { dim, into, sizes } => {
                    let sizes = match split_sizes(&t.shape, *dim, into.len(), sizes.as_deref()) {
                        Ok(s) => s,
                        Err(why) => {
                            report.invalid.push(format!(
                                "`{name}`{via} has shape {:?}; {} splits dim {dim} {why}",
                                t.shape, rule.origin
                            ));
                            continue;
                        }
                    };
                    into.iter()
                        .map(|tp| tp.fill(&refs))
                        .zip(split(&t, *dim, &sizes))
                        .collect()
                }
            };
            for (target, tensor) in produced {
                if target.len() > MAX_NAME_LEN {
                    report.invalid.push(format!(
                        "`{name}`{via}: {} makes a name longer than {MAX_NAME_LEN} bytes",
                        rule.origin
                    ));
                    continue;
                }
                if let Some((other, other_rule, _)) = out.get(&target) {
                    report.invalid.push(format!(
                        "`{target}` would come from both `{other}` ({other_rule}) and `{name}` ({})",
                        rule.origin
                    ));
                    continue;
                }
                out.insert(target, (name.clone(), rule.origin.clone(), tensor));
            }
        }
        report.produced = out
            .iter()
            .map(|(k, (from, _, _))| (k.clone(), from.clone()))
            .collect();
        metadata.insert("name_map".into(), self.name.clone());
        let store = WeightStore::from_tensors(
            &format!("{source} (through name map `{}`)", self.name),
            out.into_iter().map(|(k, (_, _, t))| (k, t)),
            metadata,
        );
        Mapping { store, report }
    }

    /// [`NameMap::map`], failing with every problem at once.
    pub fn apply(&self, store: WeightStore) -> Result<WeightStore> {
        self.map(store).into_store()
    }

    /// [`NameMap::map`] checked against the target's tensors `(name, shape)` (e.g.
    /// `Dinov2Config::tensor_specs`, `hopformer::weights::tensor_specs`), failing with every
    /// unmapped, unsupported, mis-shaped, missing or unexpected tensor at once.
    pub fn apply_expecting(
        &self,
        store: WeightStore,
        expected: &[(String, Vec<usize>)],
    ) -> Result<WeightStore> {
        let mut m = self.map(store);
        m.expect(expected);
        m.into_store()
    }

    /// Opens a safetensors file or a torch checkpoint and maps it. Tensors of a checkpoint that
    /// the map drops are left out before anything else, so that e.g. BatchNorm's int64 step
    /// counters or MANO's int64 faces under a `drop` rule do not stop the load; any other
    /// tensor that is not f32/f16/bf16 becomes a problem in the report.
    pub fn map_file(&self, path: impl AsRef<Path>) -> Result<Mapping> {
        let path = path.as_ref();
        let bytes = crate::io::read_file(path, crate::io::torch::MAX_CHECKPOINT_FILE_BYTES)?;
        let source = path.display().to_string();
        if !crate::io::torch::is_checkpoint(&bytes) {
            return Ok(self.map(WeightStore::from_bytes(&source, &bytes)?));
        }
        let mut ck = crate::io::torch::from_bytes(&source, &bytes)?;
        drop(bytes);
        let mut dropped = Vec::new();
        ck.tensors.retain(|k, _| {
            let d = self.drops(k);
            if d {
                dropped.push(k.clone());
            }
            !d
        });
        let mut invalid = Vec::new();
        for k in ck.retain_floats() {
            invalid.push(format!(
                "`{k}` is not a float32/float16/bfloat16 tensor and no `drop` rule leaves it out"
            ));
        }
        let mut m = self.map(ck.into_weight_store()?);
        for k in dropped {
            let why = match self.decide(&k) {
                Some((r, _, _)) => match &r.action {
                    Action::Drop(w) => w.clone(),
                    _ => String::new(),
                },
                None => String::new(),
            };
            m.report.dropped.push((k, why));
        }
        m.report.dropped.sort();
        m.report.invalid.extend(invalid);
        Ok(m)
    }
}

/// Sizes of the parts of a split, or why it cannot be done.
fn split_sizes(
    shape: &[usize],
    dim: usize,
    parts: usize,
    sizes: Option<&[usize]>,
) -> std::result::Result<Vec<usize>, String> {
    let Some(&n) = shape.get(dim) else {
        return Err(format!("of a tensor with {} dim(s)", shape.len()));
    };
    match sizes {
        Some(s) => {
            if s.iter().sum::<usize>() == n {
                Ok(s.to_vec())
            } else {
                Err(format!("into sizes {s:?}, which do not add up to {n}"))
            }
        }
        None => {
            if n % parts == 0 && n > 0 {
                Ok(vec![n / parts; parts])
            } else {
                Err(format!("into {parts} equal parts, and {n} does not divide"))
            }
        }
    }
}

/// Cuts `t` along `dim` into parts of `sizes` (which add up to `shape[dim]`).
fn split(t: &HostTensor, dim: usize, sizes: &[usize]) -> Vec<HostTensor> {
    let es = t.dtype.size();
    let outer: usize = t.shape[..dim].iter().product();
    let inner: usize = t.shape[dim + 1..].iter().product::<usize>() * es;
    let row = t.shape[dim] * inner;
    let mut start = 0;
    sizes
        .iter()
        .map(|&s| {
            let mut bytes = Vec::with_capacity(outer * s * inner);
            for o in 0..outer {
                let base = o * row + start * inner;
                bytes.extend_from_slice(&t.bytes[base..base + s * inner]);
            }
            start += s;
            let mut shape = t.shape.clone();
            shape[dim] = s;
            HostTensor {
                shape,
                dtype: t.dtype,
                bytes,
            }
        })
        .collect()
}

/// `t` with dims `a` and `b` swapped, in C order; `None` when it lacks one of them.
fn transposed(t: &HostTensor, a: usize, b: usize) -> Option<HostTensor> {
    let rank = t.shape.len();
    if a >= rank || b >= rank {
        return None;
    }
    let es = t.dtype.size();
    let mut in_strides = vec![es; rank];
    for d in (0..rank.saturating_sub(1)).rev() {
        in_strides[d] = in_strides[d + 1] * t.shape[d + 1];
    }
    let mut shape = t.shape.clone();
    shape.swap(a, b);
    let mut strides = in_strides.clone();
    strides.swap(a, b); // input stride of each output dim
    let mut bytes = Vec::with_capacity(t.bytes.len());
    let mut idx = vec![0usize; rank];
    for _ in 0..t.numel() {
        let off: usize = idx.iter().zip(&strides).map(|(i, s)| i * s).sum();
        bytes.extend_from_slice(&t.bytes[off..off + es]);
        for d in (0..rank).rev() {
            idx[d] += 1;
            if idx[d] < shape[d] {
                break;
            }
            idx[d] = 0;
        }
    }
    Some(HostTensor {
        shape,
        dtype: t.dtype,
        bytes,
    })
}

/// What a map did to a store, every problem included.
#[derive(Clone, Debug, Default)]
pub struct MapReport {
    /// The store mapped (a file path).
    pub source: String,
    /// The map used (a path, or `built-in name map `…``).
    pub map: String,
    /// Every output tensor, `(hopgpu name, upstream name)`, sorted by hopgpu name.
    pub produced: Vec<(String, String)>,
    /// Upstream tensors left out on purpose, `(name, why)` — not problems.
    pub dropped: Vec<(String, String)>,
    /// Upstream tensors no rule matches.
    pub unmapped: Vec<String>,
    /// Upstream tensors with no hopgpu counterpart, `(name, rule: why)`.
    pub unsupported: Vec<(String, String)>,
    /// Tensors a rule could not transform (wrong rank or size for its split or transpose),
    /// two tensors mapped to one name, or a dtype hopgpu cannot hold.
    pub invalid: Vec<String>,
    /// Expected hopgpu tensors no rule produced, `(name, shape)` (after [`Mapping::expect`]).
    pub missing: Vec<(String, Vec<usize>)>,
    /// Produced tensors the target does not have (after [`Mapping::expect`]).
    pub unexpected: Vec<String>,
    /// Produced tensors of the wrong shape (after [`Mapping::expect`]).
    pub misshaped: Vec<String>,
}

impl MapReport {
    /// Every problem, one line each, upstream names first.
    pub fn problems(&self) -> Vec<String> {
        let mut p = Vec::new();
        p.extend(
            self.unmapped
                .iter()
                .map(|n| format!("`{n}`: no rule of the name map matches it")),
        );
        p.extend(
            self.unsupported
                .iter()
                .map(|(n, why)| format!("`{n}` has no hopgpu counterpart ({why})")),
        );
        p.extend(self.invalid.iter().cloned());
        p.extend(self.misshaped.iter().cloned());
        p.extend(self.missing.iter().map(|(n, s)| {
            format!("missing tensor `{n}` (expected shape {s:?}): no upstream tensor maps to it")
        }));
        p.extend(self.unexpected.iter().map(|n| {
            let from = self
                .produced
                .iter()
                .find(|(k, _)| k == n)
                .map(|(_, f)| format!(" (from `{f}`)"))
                .unwrap_or_default();
            format!("unexpected tensor `{n}`{from}: the target has no such tensor")
        }));
        p
    }

    /// Whether nothing went wrong.
    pub fn is_clean(&self) -> bool {
        self.unmapped.is_empty()
            && self.unsupported.is_empty()
            && self.invalid.is_empty()
            && self.missing.is_empty()
            && self.unexpected.is_empty()
            && self.misshaped.is_empty()
    }
}

/// A mapped store and what happened on the way.
#[derive(Clone, Debug)]
pub struct Mapping {
    /// The tensors under hopgpu names (all that could be mapped, even when there are problems).
    pub store: WeightStore,
    /// Every problem, and what was dropped.
    pub report: MapReport,
}

impl Mapping {
    /// Checks the produced tensors against the target's `(name, shape)` list: every expected
    /// tensor not produced is missing, every produced one not expected is unexpected, and
    /// shapes must agree. Replaces the results of an earlier call.
    pub fn expect(&mut self, expected: &[(String, Vec<usize>)]) {
        let r = &mut self.report;
        r.missing.clear();
        r.unexpected.clear();
        r.misshaped.clear();
        let mut want: HashMap<&str, &[usize]> = HashMap::new();
        for (n, s) in expected {
            want.insert(n.as_str(), s.as_slice());
            match self.store.get(n) {
                None => r.missing.push((n.clone(), s.clone())),
                Some(t) if t.shape != *s => {
                    let from = r
                        .produced
                        .iter()
                        .find(|(k, _)| k == n)
                        .map(|(_, f)| f.as_str())
                        .unwrap_or("?");
                    r.misshaped.push(format!(
                        "`{n}` (from `{from}`) has shape {:?}, expected {s:?}",
                        t.shape
                    ));
                }
                Some(_) => {}
            }
        }
        for n in self.store.names() {
            if !want.contains_key(n) {
                r.unexpected.push(n.to_string());
            }
        }
    }

    /// The store, or `Error::Weights` (named by the upstream file and the map) with every
    /// problem at once.
    pub fn into_store(self) -> Result<WeightStore> {
        if self.report.is_clean() {
            Ok(self.store)
        } else {
            let map = &self.report.map;
            let through = if map.starts_with("built-in") {
                map.clone()
            } else {
                format!("name map {map}")
            };
            Err(Error::Weights {
                source: format!("{} through {through}", self.report.source),
                problems: self.report.problems(),
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::DType;

    fn t(shape: &[usize], vals: &[f32]) -> HostTensor {
        HostTensor {
            shape: shape.to_vec(),
            dtype: DType::F32,
            bytes: vals.iter().flat_map(|v| v.to_le_bytes()).collect(),
        }
    }

    #[test]
    fn patterns_match_whole_names_with_integer_and_rest_captures() {
        let p = Pattern::parse("blocks.{n}.attn.{*}").unwrap();
        assert_eq!(
            p.matches("blocks.12.attn.qkv.weight"),
            Some(vec!["12", "qkv.weight"])
        );
        assert_eq!(p.matches("blocks.x.attn.qkv"), None);
        assert_eq!(p.matches("blocks.1.attn."), None); // {*} is never empty
        let q = Pattern::parse("blocks.{c}.{n}.norm1.weight").unwrap();
        assert_eq!(q.matches("blocks.0.7.norm1.weight"), Some(vec!["0", "7"]));
        assert_eq!(q.matches("blocks.7.norm1.weight"), None);
        assert!(Pattern::parse("a{n}{m}").is_err());
        assert!(Pattern::parse("a.{n}.{n}").is_err());
        assert!(Pattern::parse("a.{N}").is_err());
        assert!(Pattern::parse("a.{n").is_err());
    }

    #[test]
    fn transpose_and_split_move_elements_as_torch_does() {
        // [[0,1,2],[3,4,5]] transposed → [[0,3],[1,4],[2,5]].
        let a = t(&[2, 3], &[0., 1., 2., 3., 4., 5.]);
        let b = transposed(&a, 0, 1).unwrap();
        assert_eq!(b.shape, vec![3, 2]);
        assert_eq!(b.to_f32(), vec![0., 3., 1., 4., 2., 5.]);
        assert!(transposed(&a, 0, 2).is_none());
        // split along dim 1 of [2, 4] into [1, 3].
        let c = t(&[2, 4], &[0., 1., 2., 3., 4., 5., 6., 7.]);
        let parts = split(&c, 1, &[1, 3]);
        assert_eq!(parts[0].to_f32(), vec![0., 4.]);
        assert_eq!(parts[1].to_f32(), vec![1., 2., 3., 5., 6., 7.]);
        assert_eq!(parts[1].shape, vec![2, 3]);
        assert!(split_sizes(&[5, 2], 0, 3, None).is_err());
        assert!(split_sizes(&[5], 1, 2, None).is_err());
    }

    #[test]
    fn integer_captures_take_every_digit_and_long_names_are_refused_unmatched() {
        assert_eq!(Pattern::parse("a{n}0").unwrap().matches("a10"), None);
        assert_eq!(
            Pattern::parse("a{n}.x").unwrap().matches("a1234567890.x"),
            None // over 9 digits
        );
        let map = NameMap::parse(
            "m",
            r#"{"format": "hopgpu name map v1", "name": "m", "rules": [
                {"match": "{*}", "to": "x.{*}"}]}"#,
        )
        .unwrap();
        let long = "a".repeat(MAX_NAME_LEN + 1);
        let store = WeightStore::from_tensors(
            "s",
            [(long, t(&[1], &[1.0])), ("b".into(), t(&[1], &[2.0]))],
            HashMap::new(),
        );
        let m = map.map(store);
        assert_eq!(m.report.invalid.len(), 1, "{:?}", m.report.invalid);
        assert!(m.report.invalid[0].contains("1025 bytes"));
        assert_eq!(m.store.names(), vec!["x.b"]);
    }

    #[test]
    fn every_builtin_map_parses() {
        for n in NameMap::builtin_names() {
            let m = NameMap::builtin(n).unwrap_or_else(|e| panic!("{n}: {e}"));
            assert!(!m.is_empty(), "{n}");
        }
    }
}
