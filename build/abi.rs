//! The Rust side of `glsl/abi/*.glsl`, generated: every `struct` as a `#[repr(C)]` Pod struct
//! (its members' comments as docs; a `…Push` struct also implements `PushConstants` with its
//! member list) and every integer `#define` as a `usize` constant. The GLSL header is the one
//! source; `tests/abi_layout.rs` checks the generated offsets against the compiled SPIR-V.

use std::fmt::Write as _;

struct Member {
    ty: String,
    name: String,
    len: Option<String>,
    doc: Vec<String>,
}

struct Struct {
    name: String,
    doc: Vec<String>,
    members: Vec<Member>,
}

/// A parsed header: its constants (name, value, doc) and structs, in order.
enum Item {
    Const(String, u64, Vec<String>),
    Struct(Struct),
}

fn rust_type(glsl: &str) -> Result<String, String> {
    Ok(match glsl {
        "uint" => "u32".into(),
        "int" => "i32".into(),
        "float" => "f32".into(),
        "vec2" => "[f32; 2]".into(),
        "vec4" => "[f32; 4]".into(),
        "uvec2" => "[u32; 2]".into(),
        "uvec4" => "[u32; 4]".into(),
        "ivec4" => "[i32; 4]".into(),
        "vec3" | "uvec3" | "ivec3" => {
            return Err(format!("`{glsl}`: std430 pads it to 16 bytes; use a vec4"))
        }
        t if t.chars().next().is_some_and(|c| c.is_ascii_uppercase()) => t.into(),
        t => return Err(format!("`{t}`: no Rust twin for this GLSL type")),
    })
}

fn parse(src: &str, file: &str) -> Result<Vec<Item>, String> {
    let mut items = Vec::new();
    let mut pending: Vec<String> = Vec::new();
    let mut open: Option<Struct> = None;
    for (i, raw) in src.lines().enumerate() {
        let at = |m: String| format!("{file}:{}: {m}", i + 1);
        let (code, trailing) = match raw.split_once("//") {
            Some((c, t)) => (c.trim(), Some(t.trim().to_string())),
            None => (raw.trim(), None),
        };
        if let Some(s) = open.as_mut() {
            if code.is_empty() {
                // A comment-only line inside a struct continues the last member's comment.
                if let (Some(t), Some(m)) = (trailing, s.members.last_mut()) {
                    m.doc.push(t);
                }
                continue;
            }
            if code == "};" {
                items.push(Item::Struct(open.take().expect("open")));
                continue;
            }
            let decl = code
                .strip_suffix(';')
                .ok_or_else(|| at(format!("expected `TYPE NAME;`, got `{code}`")))?;
            let (ty, name) = decl
                .split_once(char::is_whitespace)
                .ok_or_else(|| at(format!("expected `TYPE NAME;`, got `{code}`")))?;
            let name = name.trim();
            let (name, len) = match name.split_once('[') {
                Some((n, l)) => (n.to_string(), Some(l.trim_end_matches(']').to_string())),
                None => (name.to_string(), None),
            };
            s.members.push(Member {
                ty: rust_type(ty).map_err(at)?,
                name,
                len,
                doc: trailing.into_iter().collect(),
            });
            continue;
        }
        if code.is_empty() {
            match trailing {
                Some(t) if raw.trim_start().starts_with("//") => pending.push(t),
                _ => pending.clear(),
            }
            continue;
        }
        let doc = std::mem::take(&mut pending);
        if let Some(rest) = code.strip_prefix("#define ") {
            let mut w = rest.split_whitespace();
            let (Some(name), Some(value)) = (w.next(), w.next()) else {
                continue; // the include guard
            };
            let value: u64 = value
                .trim_end_matches('u')
                .parse()
                .map_err(|_| at(format!("#define {name}: `{value}` is not an integer")))?;
            let doc = doc.into_iter().chain(trailing).collect();
            items.push(Item::Const(name.to_string(), value, doc));
        } else if let Some(name) = code.strip_prefix("struct ") {
            let name = name.trim_end_matches('{').trim().to_string();
            open = Some(Struct {
                name,
                doc,
                members: Vec::new(),
            });
        } else if !code.starts_with("#ifndef") && !code.starts_with("#endif") {
            return Err(at(format!("unexpected `{code}` in an ABI header")));
        }
    }
    match open {
        Some(s) => Err(format!("{file}: struct {} is not closed", s.name)),
        None => Ok(items),
    }
}

fn docs(out: &mut String, indent: &str, doc: &[String]) {
    for d in doc {
        // Brackets are the header's (`W[n_out][n_in]`), not rustdoc links.
        let d = d.replace('[', "\\[").replace(']', "\\]");
        writeln!(out, "{indent}/// {d}").ok();
    }
}

/// The Rust twin of the GLSL header `src` (named `file` in errors and docs).
pub fn generate(src: &str, file: &str) -> Result<String, String> {
    let mut out = format!("// Generated by build.rs from {file}: edit the GLSL header.\n\n");
    let mut push = Vec::new();
    for item in parse(src, file)? {
        match item {
            Item::Const(name, value, doc) => {
                docs(&mut out, "", &doc);
                writeln!(
                    out,
                    "/// (`{name}` of `{file}`.)\npub const {name}: usize = {value};\n"
                )
                .ok();
            }
            Item::Struct(s) => {
                docs(&mut out, "", &s.doc);
                writeln!(out, "/// (`struct {}` of `{file}`.)", s.name).ok();
                out.push_str("#[repr(C)]\n#[derive(Clone, Copy, Debug, Default, bytemuck::Pod, bytemuck::Zeroable, PartialEq)]\n");
                writeln!(out, "pub struct {} {{", s.name).ok();
                for m in &s.members {
                    docs(&mut out, "    ", &m.doc);
                    let ty = match &m.len {
                        Some(n) => format!("[{}; {n}]", m.ty),
                        None => m.ty.clone(),
                    };
                    writeln!(out, "    pub {}: {ty},", m.name).ok();
                }
                out.push_str("}\n\n");
                if s.name.ends_with("Push") {
                    let members: Vec<String> = s
                        .members
                        .iter()
                        .map(|m| {
                            format!(
                                "(\"{}\", std::mem::offset_of!({}, {}))",
                                m.name, s.name, m.name
                            )
                        })
                        .collect();
                    writeln!(
                        out,
                        "impl crate::abi::PushConstants for {0} {{\n    const GLSL_NAME: &'static str = \"{0}\";\n    const MEMBERS: &'static [(&'static str, usize)] = &[{1}];\n}}\n",
                        s.name,
                        members.join(", ")
                    )
                    .ok();
                    push.push(s.name);
                }
            }
        }
    }
    writeln!(
        out,
        "/// Every push-constant struct: (GLSL name, members, size), for the tests that check each\n/// against the SPIR-V and each kernel's push block against its twin.\npub const PUSH_STRUCTS: &[(&str, &[(&str, usize)], usize)] = &["
    )
    .ok();
    for p in &push {
        writeln!(
            out,
            "    (\"{p}\", <{p} as crate::abi::PushConstants>::MEMBERS, std::mem::size_of::<{p}>()),"
        )
        .ok();
    }
    out.push_str("];\n");
    Ok(out)
}
