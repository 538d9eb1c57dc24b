//! The source tree's shape, read from the parsed source (syn), so that it stays what
//! docs/ARCHITECTURE.md says:
//! - the library's module import graph has no circles at any depth: with a module's submodules
//!   counted as part of it, no module uses one that uses it (a `pub use` facade is followed to
//!   the module that defines the item; `#[cfg(test)]` code is left out), and `nerf` (the GPU
//!   pipeline) uses nothing of `reference` (its twins);
//! - no Rust file of the repository (tests, benches and examples included) is over
//!   [`MAX_FILE_LINES`] lines;
//! - no function (from `fn` to its closing brace) is over [`MAX_FN_LINES`] lines;
//! - the command line holds no job logic (cli.rs);
//! - library code names what it imports (imports.rs), reads the environment in one
//!   place (environment.rs), and its messages name no command-line flags (messages.rs).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use syn::visit::Visit;

mod cli;
mod environment;
mod imports;
mod kernels;
mod messages;

const MAX_FILE_LINES: usize = 600;
const MAX_FN_LINES: usize = 120;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Every `.rs` file under `dir` (relative to the repository), sorted.
fn rs_files(dir: &str) -> Vec<PathBuf> {
    fn walk(abs: &Path, rel: &Path, out: &mut Vec<PathBuf>) {
        let Ok(entries) = std::fs::read_dir(abs) else {
            return;
        };
        for e in entries.flatten() {
            let name = e.file_name();
            let (a, r) = (abs.join(&name), rel.join(&name));
            if a.is_dir() {
                walk(&a, &r, out);
            } else if r.extension().is_some_and(|x| x == "rs") {
                out.push(r);
            }
        }
    }
    let mut out = Vec::new();
    walk(&root().join(dir), Path::new(dir), &mut out);
    out.sort();
    out
}

fn parse(rel: &Path) -> syn::File {
    let text = std::fs::read_to_string(root().join(rel)).expect("source file");
    syn::parse_file(&text).unwrap_or_else(|e| panic!("{}: {e}", rel.display()))
}

fn is_cfg_test(attrs: &[syn::Attribute]) -> bool {
    attrs.iter().any(|a| {
        a.path().is_ident("cfg")
            && a.parse_args::<syn::Meta>()
                .is_ok_and(|m| m.path().is_ident("test"))
    })
}

/// A library file's module path: `src/a/b.rs` → `a::b`, `src/a/mod.rs` → `a`, `src/lib.rs` → root.
fn module_of_file(rel: &Path) -> Vec<String> {
    let mut parts: Vec<String> = rel
        .strip_prefix("src")
        .expect("under src")
        .with_extension("")
        .iter()
        .map(|c| c.to_string_lossy().into_owned())
        .collect();
    if parts.last().is_some_and(|p| p == "mod" || p == "lib") {
        parts.pop();
    }
    parts
}

/// The paths a module names (`use` trees and `crate::`/`super::`/`self::` paths in code) and
/// the items it re-exports (`pub use`: name → path), and the paths it imports by glob.
#[derive(Default)]
struct Names {
    paths: Vec<Vec<String>>,
    reexports: Vec<(String, Vec<String>)>,
    globs: Vec<Vec<String>>,
}

fn flatten(tree: &syn::UseTree, prefix: &mut Vec<String>, out: &mut Vec<(String, Vec<String>)>) {
    match tree {
        syn::UseTree::Path(p) => {
            prefix.push(p.ident.to_string());
            flatten(&p.tree, prefix, out);
            prefix.pop();
        }
        syn::UseTree::Name(n) => {
            let mut path = prefix.clone();
            if n.ident != "self" {
                path.push(n.ident.to_string());
            }
            let name = path.last().cloned().unwrap_or_default();
            out.push((name, path));
        }
        syn::UseTree::Rename(r) => {
            let mut path = prefix.clone();
            path.push(r.ident.to_string());
            out.push((r.rename.to_string(), path));
        }
        syn::UseTree::Glob(_) => out.push(("*".into(), prefix.clone())),
        syn::UseTree::Group(g) => {
            for t in &g.items {
                flatten(t, prefix, out);
            }
        }
    }
}

impl<'ast> Visit<'ast> for Names {
    fn visit_item_mod(&mut self, m: &'ast syn::ItemMod) {
        if !is_cfg_test(&m.attrs) {
            syn::visit::visit_item_mod(self, m);
        }
    }
    fn visit_item_fn(&mut self, f: &'ast syn::ItemFn) {
        if !is_cfg_test(&f.attrs) {
            syn::visit::visit_item_fn(self, f);
        }
    }
    fn visit_item_use(&mut self, u: &'ast syn::ItemUse) {
        if is_cfg_test(&u.attrs) {
            return;
        }
        let mut items = Vec::new();
        flatten(&u.tree, &mut Vec::new(), &mut items);
        let public = !matches!(u.vis, syn::Visibility::Inherited);
        for (name, path) in items {
            if name == "*" {
                self.globs.push(path.clone());
            }
            if public {
                self.reexports.push((name, path.clone()));
            }
            self.paths.push(path);
        }
    }
    fn visit_path(&mut self, p: &'ast syn::Path) {
        let segs: Vec<String> = p.segments.iter().map(|s| s.ident.to_string()).collect();
        if segs
            .first()
            .is_some_and(|s| s == "crate" || s == "super" || s == "self")
        {
            self.paths.push(segs);
        }
        syn::visit::visit_path(self, p);
    }
}

/// The library's modules and the modules each one uses (their full paths).
fn module_graph() -> BTreeMap<Vec<String>, BTreeSet<Vec<String>>> {
    let files: Vec<PathBuf> = rs_files("src")
        .into_iter()
        .filter(|f| !f.starts_with("src/cli") && f != Path::new("src/main.rs"))
        .collect();
    let mut names = BTreeMap::new();
    for f in &files {
        let mut n = Names::default();
        n.visit_file(&parse(f));
        names.insert(module_of_file(f), n);
    }
    let modules: BTreeSet<Vec<String>> = names.keys().cloned().collect();
    // A path as written in module `me` → absolute, or None for another crate.
    let absolute = |me: &[String], path: &[String]| -> Option<Vec<String>> {
        let first = path.first()?;
        match first.as_str() {
            "crate" => Some(path[1..].to_vec()),
            "self" => Some([me, &path[1..]].concat()),
            "super" => {
                let mut base = me.to_vec();
                let mut rest = path;
                while rest.first().is_some_and(|s| s == "super") {
                    base.pop();
                    rest = &rest[1..];
                }
                Some([base.as_slice(), rest].concat())
            }
            _ => {
                let child = [me, &path[..1]].concat();
                modules.contains(&child).then(|| [me, path].concat())
            }
        }
    };
    let mut reexports: BTreeMap<Vec<String>, Vec<String>> = BTreeMap::new();
    for (me, n) in &names {
        for (name, path) in &n.reexports {
            if let Some(abs) = absolute(me, path) {
                reexports.insert([me.as_slice(), std::slice::from_ref(name)].concat(), abs);
            }
        }
    }
    // The module an absolute path's item lives in, through re-exports.
    let module_of = |path: &[String]| -> Vec<String> {
        let mut path = path.to_vec();
        for _ in 0..8 {
            let k = (0..=path.len())
                .rev()
                .find(|&k| modules.contains(&path[..k]))
                .unwrap_or(0);
            match path
                .get(k)
                .and_then(|next| reexports.get(&[&path[..k], std::slice::from_ref(next)].concat()))
            {
                Some(target) if k < path.len() => {
                    path = [target.as_slice(), &path[k + 1..]].concat();
                }
                _ => return path[..k].to_vec(),
            }
        }
        path
    };
    names
        .iter()
        .map(|(me, n)| {
            let uses = n
                .paths
                .iter()
                .filter_map(|p| absolute(me, p))
                .map(|p| module_of(&p))
                .filter(|t| t != me)
                .collect();
            (me.clone(), uses)
        })
        .collect()
}

/// A circle in `edges`, as the modules along it, if there is one.
fn find_circle(edges: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    fn dfs(
        v: &str,
        edges: &BTreeMap<String, BTreeSet<String>>,
        state: &mut BTreeMap<String, u8>,
        stack: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        state.insert(v.to_string(), 1);
        stack.push(v.to_string());
        for w in edges.get(v).into_iter().flatten() {
            match state.get(w.as_str()) {
                Some(1) => {
                    let at = stack.iter().position(|s| s == w).expect("on the stack");
                    let mut circle = stack[at..].to_vec();
                    circle.push(w.clone());
                    return Some(circle);
                }
                Some(_) => {}
                None => {
                    if let Some(c) = dfs(w, edges, state, stack) {
                        return Some(c);
                    }
                }
            }
        }
        stack.pop();
        state.insert(v.to_string(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for v in edges.keys() {
        if !state.contains_key(v.as_str()) {
            if let Some(c) = dfs(v, edges, &mut state, &mut Vec::new()) {
                return Some(c);
            }
        }
    }
    None
}

/// `edges` cut at `depth` path components, leaving out a module's edges to its own ancestors
/// and descendants (a parent re-exports its children; a child uses its parent's items).
fn at_depth(
    graph: &BTreeMap<Vec<String>, BTreeSet<Vec<String>>>,
    depth: usize,
) -> BTreeMap<String, BTreeSet<String>> {
    let cut = |m: &[String]| m[..m.len().min(depth)].join("::");
    let related = |a: &[String], b: &[String]| {
        let n = a.len().min(b.len());
        a[..n] == b[..n]
    };
    let mut out: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for (me, uses) in graph {
        for t in uses {
            let (a, b) = (&me[..me.len().min(depth)], &t[..t.len().min(depth)]);
            if !t.is_empty() && !related(a, b) {
                out.entry(cut(me)).or_default().insert(cut(t));
            }
        }
    }
    out
}

#[test]
fn the_module_graph_has_no_circles_at_any_depth() {
    let graph = module_graph();
    // The graph is read: the renderer uses the GPU layer and the GPU layer not the renderer.
    let uses = |a: &str, b: &str| {
        let a: Vec<String> = a.split("::").map(String::from).collect();
        let b: Vec<String> = b.split("::").map(String::from).collect();
        graph[&a].iter().any(|t| t.starts_with(&b))
    };
    assert!(uses("nerf::renderer", "gpu"));
    assert!(uses("nerf::fast", "nerf::renderer"));
    assert!(!uses("gpu::buffer", "nerf"));
    // The GPU pipeline never reaches into its CPU twins (they are what it is checked against).
    let into_twins: Vec<String> = graph
        .iter()
        .filter(|(m, _)| m.first().is_some_and(|s| s == "nerf"))
        .filter(|(_, uses)| {
            uses.iter()
                .any(|t| t.first().is_some_and(|s| s == "reference"))
        })
        .map(|(m, _)| m.join("::"))
        .collect();
    assert!(
        into_twins.is_empty(),
        "nerf modules that use reference: {into_twins:?}"
    );
    let deepest = graph.keys().map(Vec::len).max().unwrap_or(1);
    for depth in 1..=deepest {
        let edges = at_depth(&graph, depth);
        if let Some(c) = find_circle(&edges) {
            panic!("modules at depth {depth} use each other: {}", c.join(" → "));
        }
    }
    // The check finds a circle where there is one.
    let mut edges = at_depth(&graph, 2);
    edges
        .entry("gpu::buffer".into())
        .or_default()
        .insert("nerf::renderer".into());
    assert!(find_circle(&edges).is_some());
}

/// Every Rust file of the repository that the size rules cover.
fn all_sources() -> Vec<PathBuf> {
    ["src", "tests", "benches", "examples", "build", "build.rs"]
        .iter()
        .flat_map(|d| {
            if d.ends_with(".rs") {
                vec![PathBuf::from(d)]
            } else {
                rs_files(d)
            }
        })
        .collect()
}

#[test]
fn no_file_is_over_the_line_limit() {
    let long: Vec<String> = all_sources()
        .iter()
        .filter_map(|f| {
            let n = std::fs::read_to_string(root().join(f))
                .ok()?
                .lines()
                .count();
            (n > MAX_FILE_LINES).then(|| format!("{} ({n} lines)", f.display()))
        })
        .collect();
    assert!(
        long.is_empty(),
        "over {MAX_FILE_LINES} lines: {}",
        long.join(", ")
    );
}

/// Every function with a body in a file: (name, lines from `fn` to its closing brace).
#[derive(Default)]
struct Functions(Vec<(String, usize)>);

impl Functions {
    fn add(&mut self, sig: &syn::Signature, block: &syn::Block) {
        let start = sig.fn_token.span.start().line;
        let end = block.brace_token.span.close().end().line;
        self.0.push((sig.ident.to_string(), end + 1 - start));
    }
}

impl<'ast> Visit<'ast> for Functions {
    fn visit_item_fn(&mut self, f: &'ast syn::ItemFn) {
        self.add(&f.sig, &f.block);
        syn::visit::visit_item_fn(self, f);
    }
    fn visit_impl_item_fn(&mut self, f: &'ast syn::ImplItemFn) {
        self.add(&f.sig, &f.block);
        syn::visit::visit_impl_item_fn(self, f);
    }
    fn visit_trait_item_fn(&mut self, f: &'ast syn::TraitItemFn) {
        if let Some(b) = &f.default {
            self.add(&f.sig, b);
        }
        syn::visit::visit_trait_item_fn(self, f);
    }
}

#[test]
fn no_function_is_over_the_line_limit() {
    let mut found: BTreeMap<(String, String), usize> = BTreeMap::new();
    for f in all_sources() {
        let mut fns = Functions::default();
        fns.visit_file(&parse(&f));
        for (name, n) in fns.0 {
            let e = found.entry((f.display().to_string(), name)).or_default();
            *e = (*e).max(n);
        }
    }
    // The count is read: this test's own longest function is counted.
    assert!(found
        .keys()
        .any(|(f, n)| f == "tests/source_shape/main.rs" && n == "module_graph"));
    let long: Vec<String> = found
        .iter()
        .filter(|(_, &n)| n > MAX_FN_LINES)
        .map(|((file, name), n)| format!("{file}: `{name}` has {n} lines"))
        .collect();
    assert!(
        long.is_empty(),
        "over {MAX_FN_LINES} lines:\n{}",
        long.join("\n")
    );
}
