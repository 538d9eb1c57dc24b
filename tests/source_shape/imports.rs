//! Library code names what it imports: no glob import (`use super::*`, `pub use module::*`) of
//! the crate's own modules outside `#[cfg(test)]` code, so a reader sees where each name comes
//! from and a facade lists what it re-exports. External preludes made for globs
//! (`plotters::prelude::*`) are left alone.

use std::path::Path;

use syn::visit::Visit;

use super::{flatten, is_cfg_test, parse, rs_files};

#[derive(Default)]
struct Globs {
    /// Modules the file declares (`mod name;` or inline): a path starting with one is ours.
    local: Vec<String>,
    found: Vec<String>,
}

impl<'ast> Visit<'ast> for Globs {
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
        for (name, path) in items {
            let ours = path.first().is_some_and(|s| {
                s == "crate" || s == "super" || s == "self" || self.local.contains(s)
            });
            if name == "*" && ours {
                self.found.push(format!("{}::*", path.join("::")));
            }
        }
    }
}

fn globs_in(rel: &Path) -> Vec<String> {
    let file = parse(rel);
    let local = file
        .items
        .iter()
        .filter_map(|i| match i {
            syn::Item::Mod(m) if !is_cfg_test(&m.attrs) => Some(m.ident.to_string()),
            _ => None,
        })
        .collect();
    let mut g = Globs {
        local,
        found: Vec::new(),
    };
    g.visit_file(&file);
    g.found
}

#[test]
fn library_code_names_what_it_imports() {
    let found: Vec<String> = rs_files("src")
        .iter()
        .flat_map(|f| {
            globs_in(f)
                .into_iter()
                .map(move |g| format!("{}: use {g}", f.display()))
        })
        .collect();
    assert!(
        found.is_empty(),
        "glob imports of the crate's own modules:\n{}",
        found.join("\n")
    );
}

/// The rule finds a glob of a module the file declares and one of `super` (in a function, not
/// test code), and leaves an external prelude alone.
#[test]
fn the_glob_rule_sees_a_glob() {
    let src = "mod inner; pub use inner::*; use plotters::prelude::*; fn f() { use super::*; }";
    let file: syn::File = syn::parse_str(src).expect("parses");
    let mut g = Globs {
        local: vec!["inner".into()],
        found: Vec::new(),
    };
    g.visit_file(&file);
    assert_eq!(g.found, vec!["inner::*", "super::*"]);
}
