//! The Vulkan devices a command opens: `--device` (one) and `train --devices` (several).

use super::DeviceArgs;

impl DeviceArgs {
    pub fn context(&self) -> anyhow::Result<nerfpp::gpu::Context> {
        self.context_of(self.device.clone())
    }

    /// A context on `device` (an index or a name; None: the default pick) with this command's
    /// validation.
    pub fn context_of(&self, device: Option<String>) -> anyhow::Result<nerfpp::gpu::Context> {
        use anyhow::Context as _;
        // The fault-handling variables (memory limit, timeout, injection) come from the
        // environment; the flags override device and validation.
        let mut desc = nerfpp::gpu::ContextDesc::from_env()?;
        let named = device.clone();
        desc.device = device;
        desc.validation = self.validation;
        nerfpp::gpu::Context::new(&desc).with_context(|| match named {
            Some(d) => format!("cannot open the Vulkan device `{d}`"),
            None => "cannot open the Vulkan device".to_string(),
        })
    }

    /// One context per entry of `list` (`--devices`: indices or names, comma-separated, or
    /// `all`), in order.
    pub fn contexts(&self, list: &str) -> anyhow::Result<Vec<nerfpp::gpu::Context>> {
        let names: Vec<String> = if list.trim() == "all" {
            (0..nerfpp::gpu::list_devices()?.len())
                .map(|i| i.to_string())
                .collect()
        } else {
            list.split(',').map(|s| s.trim().to_string()).collect()
        };
        anyhow::ensure!(
            !names.is_empty() && names.iter().all(|n| !n.is_empty()),
            "--devices `{list}`: a comma-separated list of device indices or names, or `all`"
        );
        names
            .into_iter()
            .map(|n| self.context_of(Some(n)))
            .collect()
    }
}
