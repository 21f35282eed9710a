//! Generates the Rust message types from the `.msg` files under `msgs/`, so the types can
//! never drift from the definitions.
//!
//! Output (in `OUT_DIR`):
//! - `msgs.rs`: one `pub mod <pkg> { pub mod msg { .. } }` per package of
//!   `msgs/tactile_msgs/msg` and `msgs/reference/*/msg`, plus the type registry;
//! - `test_msgs.rs`: the same for `tests/msg/*/msg` (messages that exercise every feature of
//!   the generator; included by an integration test only).
//!
//! Generated code names `crate::cdr`, `crate::RosMessage` and `crate::<pkg>::msg::<Type>`, so
//! it must be included at a crate root where those resolve.

use std::collections::{BTreeMap, BTreeSet, HashSet};
use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};

const SEPARATOR: &str =
    "================================================================================";

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Prim {
    Bool,
    U8,
    I8,
    U16,
    I16,
    U32,
    I32,
    U64,
    I64,
    F32,
    F64,
}

impl Prim {
    fn parse(s: &str) -> Option<Prim> {
        Some(match s {
            "bool" => Prim::Bool,
            "byte" | "char" | "uint8" => Prim::U8,
            "int8" => Prim::I8,
            "uint16" => Prim::U16,
            "int16" => Prim::I16,
            "uint32" => Prim::U32,
            "int32" => Prim::I32,
            "uint64" => Prim::U64,
            "int64" => Prim::I64,
            "float32" => Prim::F32,
            "float64" => Prim::F64,
            _ => return None,
        })
    }
    fn rust(self) -> &'static str {
        match self {
            Prim::Bool => "bool",
            Prim::U8 => "u8",
            Prim::I8 => "i8",
            Prim::U16 => "u16",
            Prim::I16 => "i16",
            Prim::U32 => "u32",
            Prim::I32 => "i32",
            Prim::U64 => "u64",
            Prim::I64 => "i64",
            Prim::F32 => "f32",
            Prim::F64 => "f64",
        }
    }
    fn size(self) -> usize {
        match self {
            Prim::Bool | Prim::U8 | Prim::I8 => 1,
            Prim::U16 | Prim::I16 => 2,
            Prim::U32 | Prim::I32 | Prim::F32 => 4,
            Prim::U64 | Prim::I64 | Prim::F64 => 8,
        }
    }
}

#[derive(Clone, Debug)]
enum Base {
    Prim(Prim),
    /// `string` or `string<=N`.
    Str(Option<u32>),
    /// A nested message: package, name.
    Msg(String, String),
}

#[derive(Clone, Copy, Debug)]
enum Arr {
    Single,
    /// `T[]` or `T[<=N]`.
    Seq(Option<u32>),
    /// `T[N]`.
    Fixed(usize),
}

#[derive(Debug)]
struct Field {
    name: String,
    raw_type: String,
    base: Base,
    arr: Arr,
    doc: Vec<String>,
}

#[derive(Debug)]
struct Const {
    name: String,
    raw_type: String,
    value: String,
    doc: Vec<String>,
}

#[derive(Debug)]
struct Msg {
    pkg: String,
    name: String,
    path: PathBuf,
    text: String,
    doc: Vec<String>,
    fields: Vec<Field>,
    consts: Vec<Const>,
    /// Dependencies named as rosbag2 names them (the field type as written, `pkg/Type` for a
    /// same-package type), sorted like rosbag2's `std::set<std::string>`.
    deps: BTreeSet<String>,
}

/// Splits a line into content and comment at the first `#` outside quotes.
fn split_comment(line: &str) -> (&str, Option<&str>) {
    let mut quote = None;
    for (i, c) in line.char_indices() {
        match (quote, c) {
            (None, '"' | '\'') => quote = Some(c),
            (Some(q), c) if c == q => quote = None,
            (None, '#') => return (&line[..i], Some(&line[i + 1..])),
            _ => {}
        }
    }
    (line, None)
}

fn parse_type(ty: &str, pkg: &str, path: &Path) -> (Base, Arr) {
    let fail = |why: &str| -> ! { panic!("{}: type `{ty}`: {why}", path.display()) };
    let (base, arr) = match ty.find('[') {
        None => (ty, Arr::Single),
        Some(i) => {
            let inner = ty[i + 1..]
                .strip_suffix(']')
                .unwrap_or_else(|| fail("unclosed ["));
            let arr = if inner.is_empty() {
                Arr::Seq(None)
            } else if let Some(n) = inner.strip_prefix("<=") {
                Arr::Seq(Some(n.parse().unwrap_or_else(|_| fail("bad bound"))))
            } else {
                let n: usize = inner.parse().unwrap_or_else(|_| fail("bad array size"));
                if n > 32 {
                    fail("fixed arrays longer than 32 are not supported (Default/serde)");
                }
                Arr::Fixed(n)
            };
            (&ty[..i], arr)
        }
    };
    let base = if let Some(p) = Prim::parse(base) {
        Base::Prim(p)
    } else if base == "string" {
        Base::Str(None)
    } else if let Some(n) = base.strip_prefix("string<=") {
        Base::Str(Some(n.parse().unwrap_or_else(|_| fail("bad string bound"))))
    } else if base.starts_with("wstring") {
        fail("wstring is not supported")
    } else if base == "Header" {
        Base::Msg("std_msgs".into(), "Header".into())
    } else {
        let parts: Vec<&str> = base.split('/').collect();
        match parts.as_slice() {
            [name] => Base::Msg(pkg.into(), (*name).into()),
            [p, name] | [p, "msg", name] => Base::Msg((*p).into(), (*name).into()),
            _ => fail("not a message type"),
        }
    };
    (base, arr)
}

fn is_ident(s: &str) -> bool {
    !s.is_empty()
        && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
        && !s.starts_with(|c: char| c.is_ascii_digit())
}

fn parse_msg(pkg: &str, path: &Path) -> Msg {
    let text = fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let name = path
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or_else(|| panic!("{}: bad file name", path.display()))
        .to_string();
    let mut msg = Msg {
        pkg: pkg.into(),
        name,
        path: path.into(),
        text: text.clone(),
        doc: Vec::new(),
        fields: Vec::new(),
        consts: Vec::new(),
        deps: BTreeSet::new(),
    };
    let mut pending: Vec<String> = Vec::new();
    for line in text.lines() {
        let (content, comment) = split_comment(line);
        let content = content.trim();
        if content.is_empty() {
            match comment {
                Some(c) => pending.push(c.strip_prefix(' ').unwrap_or(c).trim_end().into()),
                None => {
                    if msg.fields.is_empty() && msg.consts.is_empty() && msg.doc.is_empty() {
                        msg.doc = std::mem::take(&mut pending);
                    } else {
                        pending.clear();
                    }
                }
            }
            continue;
        }
        let mut doc = std::mem::take(&mut pending);
        if let Some(c) = comment {
            doc.push(c.trim().into());
        }
        let (ty, rest) = content
            .split_once(char::is_whitespace)
            .unwrap_or_else(|| panic!("{}: bad line `{line}`", path.display()));
        let rest = rest.trim();
        let (base, arr) = parse_type(ty, pkg, path);
        if let Some((cname, value)) = rest.split_once('=').filter(|(n, _)| is_ident(n.trim())) {
            msg.consts.push(Const {
                name: cname.trim().into(),
                raw_type: ty.into(),
                value: value.trim().into(),
                doc,
            });
            continue;
        }
        // `TYPE name` or `TYPE name default`: the default is not used.
        let fname = rest.split_whitespace().next().unwrap_or_default();
        if !is_ident(fname) {
            panic!("{}: bad field name in `{line}`", path.display());
        }
        if let Base::Msg(p, n) = &base {
            let written = ty.split('[').next().unwrap_or_default();
            let dep = if written.contains('/') {
                written.to_string()
            } else {
                format!("{p}/{n}")
            };
            msg.deps.insert(dep);
        }
        msg.fields.push(Field {
            name: fname.into(),
            raw_type: ty.into(),
            base,
            arr,
            doc,
        });
    }
    msg
}

/// Every `<root>/<pkg>/msg/*.msg`, in a stable order.
fn collect(root: &Path, only: Option<&str>, out: &mut Vec<Msg>) {
    println!("cargo:rerun-if-changed={}", root.display());
    let mut pkgs: Vec<PathBuf> = fs::read_dir(root)
        .unwrap_or_else(|e| panic!("{}: {e}", root.display()))
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.join("msg").is_dir())
        .filter(|p| only.is_none_or(|o| p.file_name().and_then(|n| n.to_str()) == Some(o)))
        .collect();
    pkgs.sort();
    for pkg_dir in pkgs {
        let pkg = pkg_dir
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or_default()
            .to_string();
        let msg_dir = pkg_dir.join("msg");
        println!("cargo:rerun-if-changed={}", msg_dir.display());
        let mut files: Vec<PathBuf> = fs::read_dir(&msg_dir)
            .unwrap_or_else(|e| panic!("{}: {e}", msg_dir.display()))
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "msg"))
            .collect();
        files.sort();
        for f in files {
            println!("cargo:rerun-if-changed={}", f.display());
            out.push(parse_msg(&pkg, &f));
        }
    }
}

type Index<'a> = BTreeMap<(String, String), &'a Msg>;

fn resolve<'a>(index: &Index<'a>, dep: &str, from: &Msg) -> &'a Msg {
    let parts: Vec<&str> = dep.split('/').collect();
    let key = match parts.as_slice() {
        [p, n] | [p, "msg", n] => ((*p).to_string(), (*n).to_string()),
        _ => panic!("{}: bad dependency {dep}", from.path.display()),
    };
    index.get(&key).copied().unwrap_or_else(|| {
        panic!(
            "{}: unknown message type {dep}; add its .msg under msgs/reference/<pkg>/msg",
            from.path.display()
        )
    })
}

/// The complete `ros2msg` definition exactly as rosbag2 writes it
/// (`rosbag2_cpp/.../local_message_definition_source.cpp`, `get_full_text`): the root text,
/// then for each dependency not yet seen, depth-first, in sorted order per message: `"\n"`,
/// 80 `=`, `"\nMSG: <name as written>\n"`, its text.
fn full_definition(index: &Index<'_>, root: &Msg) -> String {
    fn rec(index: &Index<'_>, m: &Msg, seen: &mut HashSet<String>, depth: u32) -> String {
        assert!(depth < 64, "{}: recursive message", m.path.display());
        let mut out = m.text.clone();
        for dep in &m.deps {
            if seen.insert(dep.clone()) {
                out.push('\n');
                out.push_str(SEPARATOR);
                out.push_str("\nMSG: ");
                out.push_str(dep);
                out.push('\n');
                out.push_str(&rec(index, resolve(index, dep, m), seen, depth + 1));
            }
        }
        out
    }
    rec(index, root, &mut HashSet::new(), 0)
}

const KEYWORDS: &[&str] = &[
    "as", "async", "await", "break", "const", "continue", "dyn", "else", "enum", "extern", "false",
    "fn", "for", "if", "impl", "in", "let", "loop", "match", "mod", "move", "mut", "pub", "ref",
    "return", "static", "struct", "trait", "true", "type", "unsafe", "use", "where", "while",
    "abstract", "become", "box", "do", "final", "gen", "macro", "override", "priv", "try",
    "typeof", "unsized", "virtual", "yield",
];

/// The Rust identifier of a field, and whether serde needs a rename.
fn rust_ident(name: &str) -> (String, bool) {
    match name {
        "self" | "super" | "crate" | "Self" => (format!("{name}_"), true),
        n if KEYWORDS.contains(&n) => (format!("r#{n}"), false),
        n => (n.to_string(), false),
    }
}

fn base_rust(base: &Base) -> String {
    match base {
        Base::Prim(p) => p.rust().into(),
        Base::Str(_) => "::std::string::String".into(),
        Base::Msg(p, n) => format!("crate::{p}::msg::{n}"),
    }
}

fn field_rust(f: &Field) -> String {
    let b = base_rust(&f.base);
    match f.arr {
        Arr::Single => b,
        Arr::Seq(_) => format!("::std::vec::Vec<{b}>"),
        Arr::Fixed(n) => format!("[{b}; {n}]"),
    }
}

fn bound(b: Option<u32>) -> String {
    b.map_or("u32::MAX".into(), |n| n.to_string())
}

/// An expression reading one element of `base`.
fn read_one(base: &Base) -> String {
    match base {
        Base::Prim(Prim::Bool) => "r.read_bool()?".into(),
        Base::Prim(p) => format!("r.read::<{}>()?", p.rust()),
        Base::Str(None) => "r.read_string()?".into(),
        Base::Str(Some(n)) => format!("r.read_string_bounded({n})?"),
        Base::Msg(..) => format!("<{} as RosMessage>::read_cdr(r)?", base_rust(base)),
    }
}

/// If every field of `m` is the same non-bool primitive, that primitive: a sequence of such
/// messages is one contiguous block with no padding, read with a single bounds check.
fn uniform_prim(m: &Msg) -> Option<Prim> {
    let first = match m.fields.first()? {
        Field {
            base: Base::Prim(p),
            arr: Arr::Single,
            ..
        } if *p != Prim::Bool => *p,
        _ => return None,
    };
    m.fields
        .iter()
        .all(|f| matches!((&f.base, f.arr), (Base::Prim(p), Arr::Single) if *p == first))
        .then_some(first)
}

fn read_field(index: &Index<'_>, m: &Msg, f: &Field) -> String {
    if let (Base::Msg(p, n), Arr::Seq(b)) = (&f.base, f.arr) {
        let nested = resolve(index, &format!("{p}/{n}"), m);
        if let Some(prim) = uniform_prim(nested) {
            let size = prim.size();
            let stride = size * nested.fields.len();
            let inits: String = nested
                .fields
                .iter()
                .enumerate()
                .map(|(i, nf)| {
                    format!(
                        "{}: <{t} as cdr::Primitive>::from_wire(&c[{a}..{z}], e), ",
                        rust_ident(&nf.name).0,
                        t = prim.rust(),
                        a = i * size,
                        z = (i + 1) * size
                    )
                })
                .collect();
            return format!(
                "{{ let n = r.read_sequence_len({stride}, {b})?; let e = r.endian(); \
                 r.read_block({size}, n * {stride})?.chunks_exact({stride}) \
                 .map(|c| {ty} {{ {inits} }}).collect() }}",
                b = bound(b),
                ty = base_rust(&f.base),
            );
        }
    }
    match (&f.base, f.arr) {
        (_, Arr::Single) => read_one(&f.base),
        (Base::Prim(Prim::Bool), Arr::Seq(b)) => format!("r.read_bool_sequence({})?", bound(b)),
        (Base::Prim(p), Arr::Seq(b)) => format!("r.read_sequence::<{}>({})?", p.rust(), bound(b)),
        (Base::Str(sb), Arr::Seq(b)) => {
            format!("r.read_string_sequence({}, {})?", bound(b), bound(*sb))
        }
        (Base::Msg(..), Arr::Seq(b)) => format!(
            "{{ let n = r.read_sequence_len(<{t} as RosMessage>::CDR_MIN_SIZE, {b})?; \
             let mut v = ::std::vec::Vec::with_capacity(n); \
             for _ in 0..n {{ v.push(<{t} as RosMessage>::read_cdr(r)?); }} v }}",
            t = base_rust(&f.base),
            b = bound(b)
        ),
        (Base::Prim(p), Arr::Fixed(n)) if *p != Prim::Bool => {
            format!("r.read_array::<{}, {n}>()?", p.rust())
        }
        (_, Arr::Fixed(n)) => format!(
            "{{ let mut a: [{t}; {n}] = ::std::default::Default::default(); \
             for x in a.iter_mut() {{ *x = {one}; }} a }}",
            t = base_rust(&f.base),
            one = read_one(&f.base)
        ),
    }
}

fn write_one(base: &Base, v: &str) -> String {
    match base {
        Base::Prim(Prim::Bool) => format!("w.write_bool(*{v});"),
        Base::Prim(p) => format!("w.write::<{}>(*{v});", p.rust()),
        Base::Str(_) => format!("w.write_string({v});"),
        Base::Msg(..) => format!("RosMessage::write_cdr({v}, w);"),
    }
}

fn write_field(f: &Field, id: &str) -> String {
    let v = format!("self.{id}");
    match (&f.base, f.arr) {
        (Base::Prim(Prim::Bool), Arr::Single) => format!("w.write_bool({v});"),
        (Base::Prim(p), Arr::Single) => format!("w.write::<{}>({v});", p.rust()),
        (_, Arr::Single) => write_one(&f.base, &format!("&{v}")),
        (Base::Prim(Prim::Bool), Arr::Seq(_)) => format!("w.write_bool_sequence(&{v});"),
        (Base::Prim(p), Arr::Seq(_)) => format!("w.write_sequence::<{}>(&{v});", p.rust()),
        (Base::Str(_), Arr::Seq(_)) => format!("w.write_string_sequence(&{v});"),
        (Base::Msg(..), Arr::Seq(_)) => {
            format!("w.write_len({v}.len()); for x in &{v} {{ RosMessage::write_cdr(x, w); }}")
        }
        (Base::Prim(p), Arr::Fixed(_)) if *p != Prim::Bool => {
            format!("w.write_elements::<{}>(&{v});", p.rust())
        }
        (_, Arr::Fixed(_)) => format!("for x in &{v} {{ {} }}", write_one(&f.base, "x")),
    }
}

/// A const expression: a lower bound of the encoded size of a field.
fn min_size(f: &Field) -> String {
    let fixed = match &f.base {
        Base::Prim(p) => p.size(),
        Base::Str(_) => 4,
        Base::Msg(..) => {
            let one = format!("<{} as RosMessage>::CDR_MIN_SIZE", base_rust(&f.base));
            return match f.arr {
                Arr::Single => one,
                Arr::Seq(_) => "4".into(),
                Arr::Fixed(n) => format!("{n} * {one}"),
            };
        }
    };
    match f.arr {
        Arr::Single => fixed.to_string(),
        Arr::Seq(_) => "4".into(),
        Arr::Fixed(n) => (n * fixed).to_string(),
    }
}

fn const_item(m: &Msg, c: &Const) -> String {
    let fail = || -> ! {
        panic!(
            "{}: constant {} = {}: bad value for {}",
            m.path.display(),
            c.name,
            c.value,
            c.raw_type
        )
    };
    let (ty, value) = match c.raw_type.as_str() {
        "bool" => (
            "bool".to_string(),
            match c.value.as_str() {
                "true" | "True" | "1" => "true".to_string(),
                "false" | "False" | "0" => "false".to_string(),
                _ => fail(),
            },
        ),
        "float32" | "float64" => {
            let v: f64 = c.value.parse().unwrap_or_else(|_| fail());
            let t = if c.raw_type == "float32" {
                "f32"
            } else {
                "f64"
            };
            (t.to_string(), format!("{v:?}"))
        }
        t if t == "string" || t.starts_with("string<=") => {
            let v = c.value.as_str();
            let v = v
                .strip_prefix('"')
                .and_then(|v| v.strip_suffix('"'))
                .or_else(|| v.strip_prefix('\'').and_then(|v| v.strip_suffix('\'')))
                .unwrap_or(v);
            ("&'static str".to_string(), format!("{v:?}"))
        }
        t => match Prim::parse(t) {
            Some(p) => {
                let v: i128 = c.value.parse().unwrap_or_else(|_| fail());
                (p.rust().to_string(), v.to_string())
            }
            None => fail(),
        },
    };
    let mut s = doc_attrs(&c.doc, "    ");
    let _ = writeln!(s, "    pub const {}: {ty} = {value};", c.name);
    s
}

fn doc_attrs(lines: &[String], indent: &str) -> String {
    lines
        .iter()
        .map(|l| format!("{indent}#[doc = {:?}]\n", format!(" {l}")))
        .collect()
}

fn gen_msg(index: &Index<'_>, m: &Msg) -> String {
    let type_name = format!("{}/msg/{}", m.pkg, m.name);
    let mut s = String::new();
    let mut doc = vec![format!("`{type_name}`, generated from `{}`.", m.name)];
    if !m.doc.is_empty() {
        doc.push(String::new());
        doc.extend(m.doc.iter().cloned());
    }
    s += &doc_attrs(&doc, "");
    s += "#[derive(Debug, Clone, PartialEq, Default, ::serde::Serialize, ::serde::Deserialize)]\n";
    let _ = writeln!(s, "pub struct {} {{", m.name);
    for f in &m.fields {
        let (id, rename) = rust_ident(&f.name);
        s += &doc_attrs(&f.doc, "    ");
        if rename {
            let _ = writeln!(s, "    #[serde(rename = {:?})]", f.name);
        }
        let _ = writeln!(s, "    pub {id}: {},", field_rust(f));
    }
    s += "}\n\n";
    if !m.consts.is_empty() {
        let _ = writeln!(s, "impl {} {{", m.name);
        for c in &m.consts {
            s += &const_item(m, c);
        }
        s += "}\n\n";
    }
    let fields: String = m
        .fields
        .iter()
        .map(|f| format!("({:?}, {:?}), ", f.name, f.raw_type))
        .collect();
    let min: Vec<String> = m.fields.iter().map(min_size).collect();
    let min = if min.is_empty() {
        // ROS 2 gives an empty message one dummy uint8 member.
        "1".to_string()
    } else {
        min.join(" + ")
    };
    let _ = writeln!(s, "impl RosMessage for {} {{", m.name);
    let _ = writeln!(s, "    const TYPE_NAME: &'static str = {type_name:?};");
    let _ = writeln!(
        s,
        "    const DEFINITION: &'static str = {:?};",
        full_definition(index, m)
    );
    let _ = writeln!(
        s,
        "    const FIELDS: &'static [(&'static str, &'static str)] = &[{fields}];"
    );
    let _ = writeln!(s, "    const CDR_MIN_SIZE: usize = {min};");
    s += "    #[inline]\n";
    s += "    fn read_cdr(r: &mut CdrReader<'_>) -> cdr::Result<Self> {\n";
    if m.fields.is_empty() {
        s += "        r.read::<u8>()?;\n        Ok(Self {})\n";
    } else {
        s += "        Ok(Self {\n";
        for f in &m.fields {
            let (id, _) = rust_ident(&f.name);
            let _ = writeln!(s, "            {id}: {},", read_field(index, m, f));
        }
        s += "        })\n";
    }
    s += "    }\n    #[inline]\n    fn write_cdr(&self, w: &mut CdrWriter) {\n";
    if m.fields.is_empty() {
        s += "        w.write::<u8>(0);\n";
    }
    for f in &m.fields {
        let (id, _) = rust_ident(&f.name);
        let _ = writeln!(s, "        {}", write_field(f, &id));
    }
    s += "    }\n}\n\n";
    s
}

fn gen_tree(index: &Index<'_>, msgs: &[&Msg]) -> String {
    let mut by_pkg: BTreeMap<&str, Vec<&Msg>> = BTreeMap::new();
    for m in msgs {
        by_pkg.entry(&m.pkg).or_default().push(m);
    }
    let mut s = String::from("// @generated by build.rs from the .msg files; do not edit.\n\n");
    for (pkg, ms) in by_pkg {
        let _ = writeln!(s, "/// Types of the ROS 2 interface package `{pkg}`.");
        // Field docs are the .msg comments, not written as rustdoc markdown.
        s += "#[allow(rustdoc::broken_intra_doc_links, rustdoc::bare_urls)]\n";
        let _ = writeln!(
            s,
            "pub mod {pkg} {{\n/// Messages of `{pkg}`.\npub mod msg {{"
        );
        s += "#[allow(unused_imports)]\nuse crate::cdr::{self, CdrReader, CdrWriter};\n";
        s += "use crate::RosMessage;\n\n";
        for m in ms {
            s += &gen_msg(index, m);
        }
        s += "}\n}\n\n";
    }
    s
}

fn main() {
    let manifest = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").unwrap_or_default());
    let out = PathBuf::from(std::env::var("OUT_DIR").unwrap_or_default());
    let msgs_dir = manifest.join("../../msgs");
    let mut main_msgs = Vec::new();
    collect(&msgs_dir, Some("tactile_msgs"), &mut main_msgs);
    collect(&msgs_dir.join("reference"), None, &mut main_msgs);
    let mut test_msgs = Vec::new();
    collect(&manifest.join("tests/msg"), None, &mut test_msgs);

    let mut index: Index<'_> = BTreeMap::new();
    for m in main_msgs.iter().chain(&test_msgs) {
        let key = (m.pkg.clone(), m.name.clone());
        if index.insert(key, m).is_some() {
            panic!("{}: message defined twice", m.path.display());
        }
    }

    let main_refs: Vec<&Msg> = main_msgs.iter().collect();
    let mut code = gen_tree(&index, &main_refs);
    code += "/// Every generated message type: (`pkg/msg/Name`, complete definition).\n";
    code += "pub(crate) static REGISTRY: &[(&str, &str)] = &[\n";
    for m in &main_msgs {
        let _ = writeln!(
            code,
            "    (<crate::{p}::msg::{n} as crate::RosMessage>::TYPE_NAME, \
             <crate::{p}::msg::{n} as crate::RosMessage>::DEFINITION),",
            p = m.pkg,
            n = m.name
        );
    }
    code += "];\n";
    write_if_changed(&out.join("msgs.rs"), &code);

    let test_refs: Vec<&Msg> = test_msgs.iter().collect();
    write_if_changed(&out.join("test_msgs.rs"), &gen_tree(&index, &test_refs));
}

fn write_if_changed(path: &Path, code: &str) {
    if fs::read_to_string(path).ok().as_deref() != Some(code) {
        fs::write(path, code).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    }
}
