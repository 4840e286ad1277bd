//! `cargo xtask api [--bless]`: ace-core's public API as a sorted listing (items, signatures,
//! fields, variants, trait impls, `#[non_exhaustive]`), read from rustdoc's JSON output and
//! compared with the committed `ace-core/public-api.txt`. A change to the API then shows up as
//! a diff in review and fails CI until the listing is blessed with it, so no change that breaks
//! labs lands unnoticed.
//!
//! rustdoc's JSON output is unstable; `RUSTC_BOOTSTRAP=1` lets the stable toolchain write it
//! (format version checked below). The listing is for ace-core with its default features.

use std::collections::BTreeSet;
use std::path::Path;

use serde_json::Value;

/// The rustdoc JSON format versions this printer was written against.
const FORMATS: std::ops::RangeInclusive<u64> = 50..=60;

const LISTING: &str = "ace-core/public-api.txt";

pub fn api(root: &Path, bless: bool) -> Result<(), String> {
    let target = root.join("target/api");
    let status = super::cargo()
        .current_dir(root)
        .env("RUSTC_BOOTSTRAP", "1")
        .env_remove("RUSTDOCFLAGS")
        .args(["rustdoc", "-q", "-p", "ace-core", "--lib", "--target-dir"])
        .arg(&target)
        .args(["--", "-Z", "unstable-options", "--output-format", "json"])
        .args(["-A", "rustdoc::all"])
        .status()
        .map_err(|e| format!("cannot run cargo rustdoc: {e}"))?;
    if !status.success() {
        return Err(format!("cargo rustdoc (JSON) failed with {status}"));
    }
    let json = std::fs::read_to_string(target.join("doc/ace_core.json"))
        .map_err(|e| format!("cannot read rustdoc's JSON: {e}"))?;
    let doc: Value = serde_json::from_str(&json).map_err(|e| format!("rustdoc JSON: {e}"))?;
    let format = doc["format_version"].as_u64().unwrap_or(0);
    if !FORMATS.contains(&format) {
        return Err(format!(
            "rustdoc JSON format {format} is not one this listing was written for ({FORMATS:?}); update xtask/src/api.rs"
        ));
    }
    let listing = Listing::new(&doc).render();
    let path = root.join(LISTING);
    if bless {
        std::fs::write(&path, &listing).map_err(|e| format!("cannot write {LISTING}: {e}"))?;
        eprintln!("xtask: wrote {LISTING} ({} lines)", listing.lines().count());
        return Ok(());
    }
    let committed = std::fs::read_to_string(&path).unwrap_or_default();
    if committed == listing {
        eprintln!("xtask: ace-core's public API matches {LISTING}");
        return Ok(());
    }
    let old: BTreeSet<&str> = committed.lines().collect();
    let new: BTreeSet<&str> = listing.lines().collect();
    for l in old.difference(&new) {
        eprintln!("- {l}");
    }
    for l in new.difference(&old) {
        eprintln!("+ {l}");
    }
    Err(format!(
        "ace-core's public API differs from {LISTING} (- removed, + added above). If the change is \
         meant (and a removal or signature change is worth breaking labs for), run `cargo xtask api --bless` \
         and commit the listing with it."
    ))
}

struct Listing<'a> {
    index: &'a serde_json::Map<String, Value>,
    lines: BTreeSet<String>,
}

impl<'a> Listing<'a> {
    fn new(doc: &'a Value) -> Self {
        let mut l = Listing {
            index: doc["index"].as_object().expect("index"),
            lines: BTreeSet::new(),
        };
        let root = doc["root"].to_string();
        l.module(&root, "ace_core");
        l
    }

    fn render(self) -> String {
        let mut s = String::new();
        for l in self.lines {
            s.push_str(&l);
            s.push('\n');
        }
        s
    }

    fn item(&self, id: &Value) -> Option<&'a Value> {
        self.index.get(&id.to_string())
    }

    fn public(item: &Value) -> bool {
        item["visibility"] == "public" && !Self::hidden(item)
    }

    fn hidden(item: &Value) -> bool {
        // rustdoc leaves `#[doc(hidden)]` items out of the index (their ids dangle); an
        // attribute that still says so is honoured too.
        item["attrs"]
            .as_array()
            .is_some_and(|a| a.iter().any(|x| x.to_string().contains("doc(hidden)")))
    }

    fn non_exhaustive(item: &Value) -> &'static str {
        let ne = item["attrs"]
            .as_array()
            .is_some_and(|a| a.iter().any(|x| x.to_string().contains("non_exhaustive")));
        if ne { "#[non_exhaustive] " } else { "" }
    }

    fn module(&mut self, id: &str, path: &str) {
        let Some(m) = self.index.get(id) else { return };
        let items: Vec<Value> = m["inner"]["module"]["items"]
            .as_array()
            .cloned()
            .unwrap_or_default();
        for id in items {
            let Some(item) = self.item(&id) else { continue };
            if !Self::public(item) {
                continue;
            }
            let name = item["name"].as_str().unwrap_or("_");
            let here = format!("{path}::{name}");
            let (kind, inner) = match item["inner"].as_object().and_then(|o| o.iter().next()) {
                Some(k) => k,
                None => continue,
            };
            match kind.as_str() {
                "module" => {
                    self.lines.insert(format!("mod {here}"));
                    self.module(&id.to_string(), &here);
                }
                "use" => {
                    let glob = if inner["is_glob"] == true { "::*" } else { "" };
                    self.lines.insert(format!(
                        "use {path}::{} = {}{glob}",
                        inner["name"].as_str().unwrap_or("_"),
                        inner["source"].as_str().unwrap_or("?")
                    ));
                }
                "struct" => self.strukt(item, inner, &here),
                "enum" => self.enumm(item, inner, &here),
                "trait" => self.traitt(inner, &here),
                "function" => {
                    self.lines.insert(format!("fn {here}{}", sig(inner)));
                }
                "constant" => {
                    self.lines
                        .insert(format!("const {here}: {}", ty(&inner["type"])));
                }
                "static" => {
                    self.lines
                        .insert(format!("static {here}: {}", ty(&inner["type"])));
                }
                "type_alias" => {
                    self.lines.insert(format!(
                        "type {here}{} = {}",
                        generics(&inner["generics"]),
                        ty(&inner["type"])
                    ));
                }
                "macro" => {
                    self.lines.insert(format!("macro {}!", name));
                }
                other => {
                    self.lines.insert(format!("{other} {here}"));
                }
            }
        }
    }

    fn strukt(&mut self, item: &Value, s: &Value, path: &str) {
        let ne = Self::non_exhaustive(item);
        self.lines
            .insert(format!("{ne}struct {path}{}", generics(&s["generics"])));
        let kind = &s["kind"];
        if let Some(p) = kind.get("plain") {
            for f in p["fields"].as_array().into_iter().flatten() {
                if let Some(f) = self.item(f).filter(|f| Self::public(f)) {
                    self.lines.insert(format!(
                        "field {path}.{}: {}",
                        f["name"].as_str().unwrap_or("_"),
                        ty(&f["inner"]["struct_field"])
                    ));
                }
            }
        } else if let Some(t) = kind.get("tuple") {
            for (i, f) in t.as_array().into_iter().flatten().enumerate() {
                if let Some(f) = self.item(f).filter(|f| Self::public(f)) {
                    self.lines.insert(format!(
                        "field {path}.{i}: {}",
                        ty(&f["inner"]["struct_field"])
                    ));
                }
            }
        }
        self.impls(&s["impls"], path);
    }

    fn enumm(&mut self, item: &Value, e: &Value, path: &str) {
        let ne = Self::non_exhaustive(item);
        self.lines
            .insert(format!("{ne}enum {path}{}", generics(&e["generics"])));
        for v in e["variants"].as_array().into_iter().flatten() {
            let Some(v) = self.item(v) else { continue };
            let name = v["name"].as_str().unwrap_or("_");
            let kind = &v["inner"]["variant"]["kind"];
            let fields = |ids: &Value| -> Vec<String> {
                ids.as_array()
                    .into_iter()
                    .flatten()
                    .filter_map(|f| self.item(f))
                    .map(|f| {
                        let t = ty(&f["inner"]["struct_field"]);
                        match f["name"].as_str() {
                            Some(n) if !n.chars().all(|c| c.is_ascii_digit()) => {
                                format!("{n}: {t}")
                            }
                            _ => t,
                        }
                    })
                    .collect()
            };
            let shape = if let Some(t) = kind.get("tuple") {
                format!("({})", fields(t).join(", "))
            } else if let Some(s) = kind.get("struct") {
                format!(" {{ {} }}", fields(&s["fields"]).join(", "))
            } else {
                String::new()
            };
            let ne = Self::non_exhaustive(v);
            self.lines
                .insert(format!("variant {path}::{ne}{name}{shape}"));
        }
        self.impls(&e["impls"], path);
    }

    fn traitt(&mut self, t: &Value, path: &str) {
        let supers = bounds(&t["bounds"]);
        let sup = if supers.is_empty() {
            String::new()
        } else {
            format!(": {}", supers.join(" + "))
        };
        self.lines
            .insert(format!("trait {path}{}{sup}", generics(&t["generics"])));
        for i in t["items"].as_array().into_iter().flatten() {
            let Some(i) = self.item(i) else { continue };
            let name = i["name"].as_str().unwrap_or("_");
            if let Some(f) = i["inner"].get("function") {
                let provided = if f["has_body"] == true {
                    " (provided)"
                } else {
                    ""
                };
                self.lines
                    .insert(format!("trait-fn {path}::{name}{}{provided}", sig(f)));
            } else if let Some(c) = i["inner"].get("assoc_const") {
                self.lines
                    .insert(format!("trait-const {path}::{name}: {}", ty(&c["type"])));
            } else if i["inner"].get("assoc_type").is_some() {
                self.lines.insert(format!("trait-type {path}::{name}"));
            }
        }
    }

    fn impls(&mut self, ids: &Value, path: &str) {
        for id in ids.as_array().into_iter().flatten() {
            let Some(imp) = self.item(id) else { continue };
            let i = &imp["inner"]["impl"];
            if !i["blanket_impl"].is_null() {
                continue;
            }
            if i["trait"].is_null() {
                for m in i["items"].as_array().into_iter().flatten() {
                    let Some(m) = self.item(m).filter(|m| Self::public(m)) else {
                        continue;
                    };
                    let name = m["name"].as_str().unwrap_or("_");
                    if let Some(f) = m["inner"].get("function") {
                        self.lines.insert(format!("fn {path}::{name}{}", sig(f)));
                    } else if let Some(c) = m["inner"].get("assoc_const") {
                        self.lines
                            .insert(format!("const {path}::{name}: {}", ty(&c["type"])));
                    }
                }
            } else {
                let neg = if i["is_negative"] == true { "!" } else { "" };
                self.lines.insert(format!(
                    "impl{} {neg}{} for {}",
                    generics(&i["generics"]),
                    path_of(&i["trait"]),
                    ty(&i["for"])
                ));
            }
        }
    }
}

fn sig(f: &Value) -> String {
    let s = &f["sig"];
    let inputs: Vec<String> = s["inputs"]
        .as_array()
        .into_iter()
        .flatten()
        .map(|p| {
            let name = p[0].as_str().unwrap_or("_");
            if name == "self" {
                match &p[1] {
                    Value::Object(o) if o.contains_key("borrowed_ref") => {
                        let r = &p[1]["borrowed_ref"];
                        let m = if r["is_mutable"] == true { "mut " } else { "" };
                        if r["type"]["generic"] == "Self" {
                            format!("&{m}self")
                        } else {
                            format!("self: {}", ty(&p[1]))
                        }
                    }
                    t if t["generic"] == "Self" => "self".into(),
                    t => format!("self: {}", ty(t)),
                }
            } else {
                format!("{name}: {}", ty(&p[1]))
            }
        })
        .collect();
    let out = match &s["output"] {
        Value::Null => String::new(),
        t => format!(" -> {}", ty(t)),
    };
    let h = &f["header"];
    let asyncness = if h["is_async"] == true { "async " } else { "" };
    let constness = if h["is_const"] == true { "const " } else { "" };
    let unsafety = if h["is_unsafe"] == true {
        "unsafe "
    } else {
        ""
    };
    let pre = format!("{constness}{asyncness}{unsafety}");
    let pre = if pre.is_empty() {
        String::new()
    } else {
        format!(" [{}]", pre.trim_end())
    };
    format!(
        "{}({}){out}{}{pre}",
        params(&f["generics"]),
        inputs.join(", "),
        wheres(&f["generics"])
    )
}

fn generics(g: &Value) -> String {
    format!("{}{}", params(g), wheres(g))
}

fn params(g: &Value) -> String {
    let params: Vec<String> = g["params"]
        .as_array()
        .into_iter()
        .flatten()
        .filter(|p| {
            // `impl Trait` arguments appear as synthetic params; their type says it already.
            p["kind"]["type"]["is_synthetic"] != true
        })
        .map(|p| {
            let name = p["name"].as_str().unwrap_or("_").to_string();
            let k = &p["kind"];
            if let Some(t) = k.get("type") {
                let b = bounds(&t["bounds"]);
                if b.is_empty() {
                    name
                } else {
                    format!("{name}: {}", b.join(" + "))
                }
            } else if let Some(c) = k.get("const") {
                format!("const {name}: {}", ty(&c["type"]))
            } else {
                name
            }
        })
        .collect();
    if params.is_empty() {
        String::new()
    } else {
        format!("<{}>", params.join(", "))
    }
}

fn wheres(g: &Value) -> String {
    let wheres: Vec<String> = g["where_predicates"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|w| {
            let b = w.get("bound_predicate")?;
            let bs = bounds(&b["bounds"]);
            Some(format!("{}: {}", ty(&b["type"]), bs.join(" + ")))
        })
        .collect();
    if wheres.is_empty() {
        String::new()
    } else {
        format!(" where {}", wheres.join(", "))
    }
}

/// Each bound of a list of bounds (`T: A + B`, supertraits, `impl A + B`), printed.
fn bounds(list: &Value) -> Vec<String> {
    list.as_array().into_iter().flatten().map(bound).collect()
}

fn bound(b: &Value) -> String {
    if let Some(t) = b.get("trait_bound") {
        let m = if t["modifier"] == "maybe" { "?" } else { "" };
        format!("{m}{}", path_of(&t["trait"]))
    } else if let Some(l) = b.get("outlives") {
        l.as_str().unwrap_or("'_").to_string()
    } else {
        b.to_string()
    }
}

fn path_of(p: &Value) -> String {
    let name = p["path"].as_str().unwrap_or("?");
    format!("{name}{}", args(&p["args"]))
}

fn args(a: &Value) -> String {
    if let Some(ab) = a.get("angle_bracketed") {
        let mut parts: Vec<String> = ab["args"]
            .as_array()
            .into_iter()
            .flatten()
            .map(|x| {
                if let Some(t) = x.get("type") {
                    ty(t)
                } else if let Some(l) = x.get("lifetime") {
                    l.as_str().unwrap_or("'_").to_string()
                } else if let Some(c) = x.get("const") {
                    c["expr"].as_str().unwrap_or("_").to_string()
                } else {
                    "_".into()
                }
            })
            .collect();
        for c in ab["constraints"].as_array().into_iter().flatten() {
            let name = c["name"].as_str().unwrap_or("_");
            if let Some(t) = c["binding"].get("equality").and_then(|e| e.get("type")) {
                parts.push(format!("{name} = {}", ty(t)));
            } else {
                parts.push(name.to_string());
            }
        }
        if parts.is_empty() {
            String::new()
        } else {
            format!("<{}>", parts.join(", "))
        }
    } else if let Some(p) = a.get("parenthesized") {
        let ins: Vec<String> = p["inputs"]
            .as_array()
            .into_iter()
            .flatten()
            .map(ty)
            .collect();
        let out = match &p["output"] {
            Value::Null => String::new(),
            t => format!(" -> {}", ty(t)),
        };
        format!("({}){out}", ins.join(", "))
    } else {
        String::new()
    }
}

fn ty(t: &Value) -> String {
    let Some((k, v)) = t.as_object().and_then(|o| o.iter().next()) else {
        return t.as_str().unwrap_or("?").to_string();
    };
    match k.as_str() {
        "resolved_path" => path_of(v),
        "generic" | "primitive" => v.as_str().unwrap_or("?").to_string(),
        "tuple" => {
            let parts: Vec<String> = v.as_array().into_iter().flatten().map(ty).collect();
            format!("({})", parts.join(", "))
        }
        "slice" => format!("[{}]", ty(v)),
        "array" => format!("[{}; {}]", ty(&v["type"]), v["len"].as_str().unwrap_or("_")),
        "borrowed_ref" => {
            let lt = v["lifetime"]
                .as_str()
                .map(|l| format!("{l} "))
                .unwrap_or_default();
            let m = if v["is_mutable"] == true { "mut " } else { "" };
            format!("&{lt}{m}{}", ty(&v["type"]))
        }
        "raw_pointer" => {
            let m = if v["is_mutable"] == true {
                "mut"
            } else {
                "const"
            };
            format!("*{m} {}", ty(&v["type"]))
        }
        "dyn_trait" => {
            let traits: Vec<String> = v["traits"]
                .as_array()
                .into_iter()
                .flatten()
                .map(|p| path_of(&p["trait"]))
                .collect();
            let lt = v["lifetime"]
                .as_str()
                .map(|l| format!(" + {l}"))
                .unwrap_or_default();
            format!("dyn {}{lt}", traits.join(" + "))
        }
        "impl_trait" => {
            let b = bounds(v);
            format!("impl {}", b.join(" + "))
        }
        "qualified_path" => {
            let tr = if v["trait"].is_null() {
                String::new()
            } else {
                format!(" as {}", path_of(&v["trait"]))
            };
            format!(
                "<{}{tr}>::{}",
                ty(&v["self_type"]),
                v["name"].as_str().unwrap_or("_")
            )
        }
        "function_pointer" => format!("fn{}", sig(v)),
        "infer" => "_".into(),
        _ => t.to_string(),
    }
}
