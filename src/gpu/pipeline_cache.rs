//! A `VkPipelineCache` per device, kept on disk between runs: loaded when the context is
//! created and written back (atomically) when it is dropped, if pipelines were added. The file
//! is keyed by vendor, device, driver version and pipeline-cache UUID; one whose header does
//! not match the device (another driver, a corrupt file) is ignored with a warning and
//! replaced. `NERFPP_PIPELINE_CACHE=0` turns it off; `NERFPP_CACHE_DIR` moves it (default
//! `$XDG_CACHE_HOME/nerfpp`, else `~/.cache/nerfpp`).

use std::path::PathBuf;

use ash::vk;

/// The largest cache file read back (a bound on what a corrupt file can make us allocate).
const MAX_CACHE_BYTES: u64 = 512 << 20;

/// What identifies the device a cache was written by.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CacheKey {
    pub vendor_id: u32,
    pub device_id: u32,
    pub driver_version: u32,
    pub uuid: [u8; vk::UUID_SIZE],
}

impl CacheKey {
    pub fn file_name(&self) -> String {
        let uuid: String = self.uuid.iter().map(|b| format!("{b:02x}")).collect();
        format!(
            "pipelines-{:04x}-{:04x}-{:08x}-{uuid}.bin",
            self.vendor_id, self.device_id, self.driver_version
        )
    }

    /// Whether `data` starts with the `VkPipelineCacheHeaderVersionOne` of this device.
    pub fn matches(&self, data: &[u8]) -> Result<(), String> {
        if data.len() < 32 {
            return Err(format!("{} bytes: shorter than a cache header", data.len()));
        }
        let u32_at =
            |o: usize| u32::from_le_bytes([data[o], data[o + 1], data[o + 2], data[o + 3]]);
        let (len, version) = (u32_at(0), u32_at(4));
        if len < 32 || version != vk::PipelineCacheHeaderVersion::ONE.as_raw() as u32 {
            return Err(format!(
                "header length {len}, version {version}: not a version-one cache"
            ));
        }
        if u32_at(8) != self.vendor_id || u32_at(12) != self.device_id || data[16..32] != self.uuid
        {
            return Err("written by another device or driver".into());
        }
        Ok(())
    }
}

/// Where caches live by the environment ([`super::ContextDesc::from_env`]): `None` where
/// `NERFPP_PIPELINE_CACHE` is 0 or false, else `NERFPP_CACHE_DIR`, `$XDG_CACHE_HOME/nerfpp` or
/// `~/.cache/nerfpp`.
pub fn dir_from_env() -> Option<PathBuf> {
    if std::env::var("NERFPP_PIPELINE_CACHE")
        .is_ok_and(|v| v == "0" || v.eq_ignore_ascii_case("false"))
    {
        return None;
    }
    if let Some(d) = std::env::var_os("NERFPP_CACHE_DIR").filter(|d| !d.is_empty()) {
        return Some(PathBuf::from(d));
    }
    if let Some(d) = std::env::var_os("XDG_CACHE_HOME").filter(|d| !d.is_empty()) {
        return Some(PathBuf::from(d).join("nerfpp"));
    }
    std::env::var_os("HOME")
        .filter(|d| !d.is_empty())
        .map(|h| PathBuf::from(h).join(".cache").join("nerfpp"))
}

/// The cache's initial data from `path`, if it is this device's.
pub fn load(path: &std::path::Path, key: &CacheKey) -> Vec<u8> {
    let len = match std::fs::metadata(path) {
        Ok(m) => m.len(),
        Err(_) => return Vec::new(),
    };
    if len > MAX_CACHE_BYTES {
        log::warn!("pipeline cache {}: {len} bytes, ignored", path.display());
        return Vec::new();
    }
    match crate::io::bounded::read(path, MAX_CACHE_BYTES) {
        Ok(data) => match key.matches(&data) {
            Ok(()) => data,
            Err(why) => {
                log::warn!(
                    "pipeline cache {} ignored ({why}) and removed",
                    path.display()
                );
                let _ = std::fs::remove_file(path);
                Vec::new()
            }
        },
        Err(e) => {
            log::warn!("pipeline cache {}: {e}; ignored", path.display());
            Vec::new()
        }
    }
}

/// Writes the cache's data to `path` (atomically); a failure is a warning, never an error.
pub fn store(path: &std::path::Path, data: &[u8]) {
    let result = path
        .parent()
        .map(std::fs::create_dir_all)
        .unwrap_or(Ok(()))
        .and_then(|()| crate::io::write_atomic(path, data));
    if let Err(e) = result {
        log::warn!("pipeline cache {} not written: {e}", path.display());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_header_must_be_this_devices() {
        let key = CacheKey {
            vendor_id: 0x10de,
            device_id: 0x2330,
            driver_version: 7,
            uuid: [3; 16],
        };
        let mut h = vec![0u8; 40];
        h[0..4].copy_from_slice(&32u32.to_le_bytes());
        h[4..8].copy_from_slice(&1u32.to_le_bytes());
        h[8..12].copy_from_slice(&0x10deu32.to_le_bytes());
        h[12..16].copy_from_slice(&0x2330u32.to_le_bytes());
        h[16..32].copy_from_slice(&[3; 16]);
        assert_eq!(key.matches(&h), Ok(()));
        let mut other = h.clone();
        other[20] = 9;
        assert!(key.matches(&other).unwrap_err().contains("another device"));
        assert!(key.matches(&h[..20]).is_err());
        assert!(key
            .matches(b"garbage garbage garbage garbage garbage")
            .is_err());
        assert!(key
            .file_name()
            .starts_with("pipelines-10de-2330-00000007-0303"));
    }
}
