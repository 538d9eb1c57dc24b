//! What the render studies among the examples share: the model and the capture named on their
//! command line, and the options of the model's exact render.

use nerfpp::model::Model;
use nerfpp::nerf::RenderOptions;
use nerfpp::scene::dataset::Dataset;

/// The model file and the capture folder (any format `nerfpp import` reads) at these paths.
pub fn model_and_data(model: &str, data: &str) -> (Model, Dataset) {
    let model = Model::load(std::path::Path::new(model)).expect("model");
    let ds = nerfpp::scene::formats::read(
        std::path::Path::new(data),
        nerfpp::scene::formats::Format::Auto,
        &Default::default(),
    )
    .expect("data");
    (model, ds)
}

/// The exact render of `model`, its last level only.
pub fn exact_options(model: &Model) -> RenderOptions {
    RenderOptions {
        all_levels: false,
        numeric: model.numeric_mode(),
        ..Default::default()
    }
}
