//! The command line holds no job logic: its modules (`src/cli/`) parse flags into the library's
//! settings (`nerfpp::job`), draw progress and print, and reach none of what a job is made of —
//! no renderer, no probe or plan, no frame loop, no frames record, no timing, no training
//! loop. Read from every path the parsed source names and every method it calls, outside
//! `#[cfg(test)]` code.

use std::path::PathBuf;

use syn::visit::Visit;

use super::{flatten, is_cfg_test, parse, rs_files};

/// Path segments of a job's pieces: the renderer and its passes, the probe and the plan, the
/// frames record, the benchmark's timing, the training loop and its step (and `job::path`,
/// the path job's loop).
const JOB_PIECES: &[&str] = &[
    "Renderer",
    "fast",
    "plan",
    "probe",
    "frames_record",
    "FramesRecord",
    "render_frame",
    "Ladder",
    "forward",
    "forward_kept",
    "knob_table",
    "alu_ceiling",
    "Trainer",
    "train_step",
    "reference",
];

/// Methods that do a job's work.
const JOB_METHODS: &[&str] = &["render", "occupancy", "density_lattices", "step"];

#[derive(Default)]
struct Uses {
    found: Vec<String>,
}

impl Uses {
    fn path(&mut self, segs: Vec<String>) {
        // `nerfpp::…` paths only (the CLI's own modules are its own), and not the errors a
        // piece returns (the CLI words them: errors.rs).
        let piece = segs
            .iter()
            .skip(1)
            .any(|s| JOB_PIECES.contains(&s.as_str()))
            || segs.windows(2).any(|w| w[0] == "job" && w[1] == "path");
        if segs.first().is_some_and(|s| s == "nerfpp")
            && piece
            && !segs.iter().any(|s| s.ends_with("Error"))
        {
            self.found.push(segs.join("::"));
        }
    }
}

impl<'ast> Visit<'ast> for Uses {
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
    fn visit_use_tree(&mut self, t: &'ast syn::UseTree) {
        let mut out = Vec::new();
        flatten(t, &mut Vec::new(), &mut out);
        for (_, p) in out {
            self.path(p);
        }
    }
    fn visit_path(&mut self, p: &'ast syn::Path) {
        self.path(p.segments.iter().map(|s| s.ident.to_string()).collect());
        syn::visit::visit_path(self, p);
    }
    fn visit_expr_method_call(&mut self, m: &'ast syn::ExprMethodCall) {
        let name = m.method.to_string();
        if JOB_METHODS.contains(&name.as_str()) {
            self.found.push(format!(".{name}(..)"));
        }
        syn::visit::visit_expr_method_call(self, m);
    }
}

fn uses_in(rel: &std::path::Path) -> Vec<String> {
    let mut u = Uses::default();
    u.visit_file(&parse(rel));
    u.found
}

#[test]
fn the_command_line_holds_no_job_logic() {
    let files: Vec<PathBuf> = rs_files("src/cli");
    assert!(files.len() > 10, "the CLI's modules: {files:?}");
    let found: Vec<String> = files
        .iter()
        .flat_map(|f| {
            uses_in(f)
                .into_iter()
                .map(move |u| format!("{}: {u}", f.display()))
        })
        .collect();
    assert!(
        found.is_empty(),
        "the command line reaches into a job's pieces (move the logic into nerfpp::job):\n{}",
        found.join("\n")
    );
}

/// The rule sees a renderer built, a frame loop's call and a method that renders, and leaves
/// the library's job API and test code alone.
#[test]
fn the_job_logic_rule_sees_a_renderer_and_a_render_call() {
    let src = r#"
        use nerfpp::job::{PathRender, Quiet};
        use nerfpp::nerf::job::render_frame;
        use nerfpp::frames_record::FramesError;
        use nerfpp::job::path::PathJob;
        fn f(ctx: &nerfpp::gpu::Context) {
            let r = nerfpp::nerf::Renderer::new(ctx, m, o);
            r.render(&rays, &opts);
            PathRender::new("m", "p", "o").run(ctx, &Quiet);
        }
        #[cfg(test)]
        mod tests { fn g() { nerfpp::nerf::fast::candidates(8); } }
    "#;
    let mut u = Uses::default();
    u.visit_file(&syn::parse_file(src).expect("parses"));
    assert_eq!(
        u.found,
        [
            "nerfpp::nerf::job::render_frame",
            "nerfpp::job::path::PathJob",
            "nerfpp::nerf::Renderer::new",
            ".render(..)"
        ]
    );
}
