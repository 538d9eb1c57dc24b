//! `nerfpp`: parse the command line and dispatch to `cli::*`.

mod cli;

use clap::Parser;

fn main() -> std::process::ExitCode {
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("warn")).init();
    let args = cli::Cli::parse();
    // The image budget: $NERFPP_IMAGE_PIXELS where it is a positive number.
    if let Some(n) = std::env::var("NERFPP_IMAGE_PIXELS")
        .ok()
        .and_then(|s| s.trim().replace('_', "").parse::<u64>().ok())
        .filter(|&n| n > 0)
    {
        nerfpp::image_io::set_image_pixel_budget(n);
    }
    // The plots' font: $NERFPP_FONT before the usual places.
    let font = std::env::var_os("NERFPP_FONT").filter(|f| !f.is_empty());
    nerfpp::plot::init_font(font.as_deref().map(std::path::Path::new));
    // A command that runs Vulkan work goes to the fastest lavapipe where there is no GPU.
    if !matches!(
        args.command,
        cli::Command::Import(_)
            | cli::Command::Inspect(_)
            | cli::Command::Path(_)
            | cli::Command::Synth(_)
            | cli::Command::Video(_)
    ) {
        cli::lavapipe::run_on_newest();
    }
    let result = match args.command {
        cli::Command::Demo(a) => cli::demo::run(a),
        cli::Command::Info(a) => cli::info::run(a),
        cli::Command::RenderRays(a) => cli::render_rays::run(a),
        cli::Command::Render(a) => cli::render::run(a),
        cli::Command::Eval(a) => cli::eval::run(a),
        cli::Command::Bench(a) => cli::bench::run(a),
        cli::Command::Import(a) => cli::scene::import(a),
        cli::Command::Inspect(a) => cli::scene::inspect(a),
        cli::Command::Path(a) => cli::scene::path(a),
        cli::Command::Synth(a) => cli::scene::synth(a),
        cli::Command::Train(a) => cli::train::run(a),
        cli::Command::ImportModel(a) => cli::import_model::run(a),
        cli::Command::Video(a) => cli::video::run(a),
    };
    // Every context is dropped by now, so the layer has said all it will. An error it reported
    // fails the command even where the work itself succeeded.
    let (errors, first) = nerfpp::gpu::process_validation_errors();
    match result {
        Ok(()) if errors == 0 => std::process::ExitCode::SUCCESS,
        Ok(()) => {
            eprintln!(
                "error: the Vulkan validation layer reported {errors} error(s); the first: {}",
                first.unwrap_or_default()
            );
            std::process::ExitCode::FAILURE
        }
        Err(e) => {
            eprintln!("error: {}", cli::errors::describe(&e));
            if errors > 0 {
                eprintln!(
                    "error: the Vulkan validation layer also reported {errors} error(s); the first: {}",
                    first.unwrap_or_default()
                );
            }
            std::process::ExitCode::FAILURE
        }
    }
}
