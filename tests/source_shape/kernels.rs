//! docs/ARCHITECTURE.md's kernel table against the reflected kernel table and the source:
//! every kernel one row, its source and push struct as reflected, its pipeline field and twins
//! existing.

use super::*;

/// The library file of module `path` (`a::b` → src/a/b.rs or src/a/b/mod.rs).
fn module_file(path: &[&str]) -> Option<PathBuf> {
    let base = Path::new("src").join(path.join("/"));
    [base.with_extension("rs"), base.join("mod.rs")]
        .into_iter()
        .find(|p| root().join(p).is_file())
}

/// Top-level functions, and struct fields by struct, of a parsed file.
#[derive(Default)]
struct Items {
    fns: BTreeSet<String>,
    fields: BTreeMap<String, BTreeSet<String>>,
}

impl<'ast> Visit<'ast> for Items {
    fn visit_item_fn(&mut self, f: &'ast syn::ItemFn) {
        self.fns.insert(f.sig.ident.to_string());
    }
    fn visit_item_struct(&mut self, s: &'ast syn::ItemStruct) {
        let fields = s
            .fields
            .iter()
            .filter_map(|f| f.ident.as_ref().map(ToString::to_string))
            .collect();
        self.fields.insert(s.ident.to_string(), fields);
    }
}

fn items_of(file: &Path) -> Items {
    let mut items = Items::default();
    items.visit_file(&parse(file));
    items
}

/// Whether `crate_path` (`a::b::f`) names a function of the library.
fn fn_exists(crate_path: &str) -> bool {
    let parts: Vec<&str> = crate_path.split("::").collect();
    let (name, module) = parts.split_last().expect("a path");
    module_file(module).is_some_and(|f| items_of(&f).fns.contains(*name))
}

#[test]
fn every_kernel_has_one_row_naming_its_source_pipeline_push_struct_and_twin() {
    let doc = std::fs::read_to_string(root().join("docs/ARCHITECTURE.md")).expect("doc");
    let section = doc
        .split("\n## Kernels\n")
        .nth(1)
        .and_then(|s| s.split("\n## ").next())
        .expect("a Kernels section in docs/ARCHITECTURE.md");
    let rows: Vec<Vec<&str>> = section
        .lines()
        .filter(|l| l.starts_with("| ") && !l.starts_with("| kernel"))
        .map(|l| l.trim_matches('|').split('|').map(str::trim).collect())
        .collect();
    // Struct fields anywhere in the library (pipelines live in nerf/ and bench/).
    let mut fields: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for f in rs_files("src") {
        for (s, fs) in items_of(&f).fields {
            fields.entry(s).or_default().extend(fs);
        }
    }
    // The push structs (generated from glsl/abi/*.glsl into nerfpp::abi).
    let abi: BTreeSet<&str> = nerfpp::abi::render::PUSH_STRUCTS
        .iter()
        .chain(nerfpp::abi::layer::PUSH_STRUCTS)
        .map(|(name, _, _)| *name)
        .collect();
    let mut seen = BTreeSet::new();
    let mut wrong = Vec::new();
    for row in &rows {
        let [names, glsl, pipeline, push, twins] = row[..] else {
            panic!("a row of five columns: {row:?}");
        };
        for name in names.split(", ") {
            assert!(seen.insert(name), "`{name}` has two rows");
            let Some(k) = nerfpp::kernels::kernel(name) else {
                wrong.push(format!("`{name}` is not a kernel of glsl/permutations"));
                continue;
            };
            if k.source != glsl {
                wrong.push(format!("`{name}`: its source is {}, not {glsl}", k.source));
            }
            // One name: the push struct is the kernel's (stage's) name in CamelCase.
            if !name.starts_with(&snake(push.trim_end_matches("Push"))) {
                wrong.push(format!(
                    "`{name}`: its push struct {push} is not named after it"
                ));
            }
            if k.push_struct != Some(push) {
                wrong.push(format!(
                    "`{name}`: its push block holds {:?}, not {push}",
                    k.push_struct
                ));
            }
        }
        if !abi.contains(push) {
            wrong.push(format!("{push}: no such push struct in glsl/abi/"));
        }
        let pipeline_ok = match pipeline.strip_prefix("fn ") {
            Some(f) => fn_exists(f),
            None => pipeline
                .split_once('.')
                .is_some_and(|(s, f)| fields.get(s).is_some_and(|fs| fs.contains(f))),
        };
        if !pipeline_ok {
            wrong.push(format!("{names}: pipeline {pipeline} not found"));
        }
        for twin in twins.split(", ") {
            if !fn_exists(twin) {
                wrong.push(format!(
                    "{names}: twin {twin} is not a function of the library"
                ));
            }
        }
        // One name: the first twin is in the file of the kernel's stage.
        let first = twins.split(", ").next().unwrap_or_default();
        if glsl.starts_with("glsl/bench/") {
            if !first.starts_with("bench::probes::") {
                wrong.push(format!(
                    "{names}: a probe's twin stands beside it in bench::probes"
                ));
            }
        } else {
            for name in names.split(", ") {
                match stage_of(name) {
                    Some(stage) if first.starts_with(&format!("reference::{stage}::")) => {}
                    stage => wrong.push(format!(
                        "`{name}`: its first twin {first} is not in reference::{}",
                        stage.unwrap_or("<no twin module named after it>")
                    )),
                }
            }
        }
    }
    for k in nerfpp::kernels::KERNELS {
        if !seen.contains(k.name) {
            wrong.push(format!("kernel `{}` has no row", k.name));
        }
    }
    // The check reads what it checks: a twin that does not exist is found, and the stages.
    assert!(!fn_exists("reference::render::no_such_twin"));
    assert!(fn_exists("reference::render::render_culled"));
    assert_eq!(stage_of("mlp_fwd_coopmat_bg"), Some("mlp_fwd_coopmat"));
    assert_eq!(stage_of("wgrad_reduce"), Some("wgrad"));
    assert_eq!(stage_of("render_everything"), None);
    assert!(
        wrong.is_empty(),
        "docs/ARCHITECTURE.md, Kernels:\n{}",
        wrong.join("\n")
    );
}

/// `MlpFwd` → `mlp_fwd`, `PackF16` → `pack_f16`.
fn snake(camel: &str) -> String {
    let mut out = String::new();
    for (i, c) in camel.chars().enumerate() {
        if c.is_ascii_uppercase() && i > 0 {
            out.push('_');
        }
        out.push(c.to_ascii_lowercase());
    }
    out
}

/// The stage of kernel `name`: the longest module of `src/reference/` (a file of its own, not
/// a composition of stages) whose name `name` is or starts with followed by `_`.
fn stage_of(name: &str) -> Option<&'static str> {
    // The compositions and shared geometry: files of reference/ that are no kernel's stage.
    const NOT_STAGES: [&str; 5] = ["mod", "render", "backward", "occupancy", "sphere"];
    static MODULES: std::sync::OnceLock<Vec<String>> = std::sync::OnceLock::new();
    let modules = MODULES.get_or_init(|| {
        std::fs::read_dir(root().join("src/reference"))
            .expect("src/reference")
            .flatten()
            .filter_map(|e| {
                let n = e.file_name().to_string_lossy().into_owned();
                n.strip_suffix(".rs").map(str::to_string)
            })
            .filter(|m| !NOT_STAGES.contains(&m.as_str()))
            .collect()
    });
    modules
        .iter()
        .filter(|m| name == m.as_str() || name.starts_with(&format!("{m}_")))
        .max_by_key(|m| m.len())
        .map(String::as_str)
}
