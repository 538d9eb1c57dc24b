//! The library reads the environment in one place: [`nerfpp::gpu::ContextDesc::from_env`]
//! (and the pipeline cache's folder it asks for), a constructor a program calls when it wants
//! the `NERFPP_*` variables; everything else (the ffmpeg program, the plots' font, shard
//! indices from a scheduler) is read by the command line and handed down.

use syn::visit::Visit;

use super::{is_cfg_test, parse, rs_files};

/// Functions of the library allowed to read the environment.
const READERS: &[&str] = &["from_env", "dir_from_env"];

#[derive(Default)]
struct Reads {
    fns: Vec<String>,
    found: Vec<String>,
}

impl<'ast> Visit<'ast> for Reads {
    fn visit_item_mod(&mut self, m: &'ast syn::ItemMod) {
        if !is_cfg_test(&m.attrs) {
            syn::visit::visit_item_mod(self, m);
        }
    }
    fn visit_item_fn(&mut self, f: &'ast syn::ItemFn) {
        if !is_cfg_test(&f.attrs) {
            self.fns.push(f.sig.ident.to_string());
            syn::visit::visit_item_fn(self, f);
            self.fns.pop();
        }
    }
    fn visit_impl_item_fn(&mut self, f: &'ast syn::ImplItemFn) {
        if !is_cfg_test(&f.attrs) {
            self.fns.push(f.sig.ident.to_string());
            syn::visit::visit_impl_item_fn(self, f);
            self.fns.pop();
        }
    }
    fn visit_path(&mut self, p: &'ast syn::Path) {
        let segs: Vec<String> = p.segments.iter().map(|s| s.ident.to_string()).collect();
        let reads = segs.windows(2).any(|w| {
            w[0] == "env" && ["var", "var_os", "vars", "vars_os"].contains(&w[1].as_str())
        });
        let allowed = self
            .fns
            .last()
            .is_some_and(|f| READERS.contains(&f.as_str()));
        if reads && !allowed {
            let at = self.fns.last().cloned().unwrap_or_else(|| "(item)".into());
            self.found.push(format!("`{}` in `{at}`", segs.join("::")));
        }
        syn::visit::visit_path(self, p);
    }
}

fn reads_in(file: &syn::File) -> Vec<String> {
    let mut r = Reads::default();
    r.visit_file(file);
    r.found
}

#[test]
fn the_library_reads_the_environment_only_where_asked_to() {
    let found: Vec<String> = rs_files("src")
        .iter()
        .filter(|f| !f.starts_with("src/cli") && !f.ends_with("src/main.rs"))
        .flat_map(|f| {
            reads_in(&parse(f))
                .into_iter()
                .map(move |r| format!("{}: {r}", f.display()))
        })
        .collect();
    assert!(
        found.is_empty(),
        "environment read outside {READERS:?}:\n{}",
        found.join("\n")
    );
}

#[test]
fn the_environment_rule_sees_a_read() {
    let src =
        "fn from_env() { std::env::var(\"A\"); } fn other() { let _ = std::env::var_os(\"B\"); }
               #[cfg(test)] mod tests { fn t() { std::env::var(\"C\"); } }";
    let file: syn::File = syn::parse_str(src).expect("parses");
    assert_eq!(reads_in(&file), vec!["`std::env::var_os` in `other`"]);
}
