//! Library code names what it imports: no glob import (`use super::*`, `pub use module::*`) of
//! the crate's own modules outside `#[cfg(test)]` code, so a reader sees where each name comes
//! from and a facade lists what it re-exports. External preludes made for globs
//! (`plotters::prelude::*`) are left alone.

use std::path::Path;

use syn::visit::Visit;

use super::{is_cfg_test, parse, rs_files, Names};

/// The globs of `file` that import the crate's own modules (`crate::`, `super::`, `self::` or
/// a module the file declares), outside `#[cfg(test)]` code: read from the module graph's
/// own record of the file's `use` trees.
fn globs_of(file: &syn::File) -> Vec<String> {
    let local: Vec<String> = file
        .items
        .iter()
        .filter_map(|i| match i {
            syn::Item::Mod(m) if !is_cfg_test(&m.attrs) => Some(m.ident.to_string()),
            _ => None,
        })
        .collect();
    let mut names = Names::default();
    names.visit_file(file);
    names
        .globs
        .into_iter()
        .filter(|path| {
            path.first()
                .is_some_and(|s| s == "crate" || s == "super" || s == "self" || local.contains(s))
        })
        .map(|path| format!("{}::*", path.join("::")))
        .collect()
}

fn globs_in(rel: &Path) -> Vec<String> {
    globs_of(&parse(rel))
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
    assert_eq!(globs_of(&file), vec!["inner::*", "super::*"]);
}
