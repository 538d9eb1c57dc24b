//! A camera file of either kind — a nerfstudio camera path ([`super::nerfstudio`]) or
//! nerfpp's path JSON ([`super::path`]) — told apart by its keys: the one place that knows
//! both readers, so that neither depends on the other.

/// Reads a camera file of either kind: a nerfstudio camera path (taken back through
/// `dataparser` and on through `scene` where given; with its own `fps`), or nerfpp's path JSON
/// ([`super::path::parse_json`]), for which the two transforms are an error.
pub fn read_camera_file(
    path: &std::path::Path,
    dataparser: Option<&super::nerfstudio::DataparserTransform>,
    scene: Option<&super::dataset::Similarity>,
) -> Result<(Vec<super::dataset::View>, Option<f64>), super::dataset::DatasetError> {
    use super::dataset::invalid;
    let v: serde_json::Value = serde_json::from_str(&super::formats::read_text(path)?)
        .map_err(|e| invalid(path, format!("not JSON: {e}")))?;
    if super::nerfstudio::is_camera_path(&v) {
        let cp = super::nerfstudio::parse_camera_path(&v, path, dataparser, scene)?;
        return Ok((cp.views, cp.fps));
    }
    if dataparser.is_some() || scene.is_some() {
        return Err(super::dataset::DatasetError::TransformOfNoCameraPath { path: path.into() });
    }
    Ok((super::path::parse_value(&v, path)?, None))
}
