//! `nerfpp info`: what each Vulkan device offers the kernels.

use super::InfoArgs;

pub fn run(args: InfoArgs) -> anyhow::Result<()> {
    let devices = nerfpp::gpu::list_devices()?;
    if devices.is_empty() {
        anyhow::bail!(
            "no Vulkan device found (install mesa-vulkan-drivers for lavapipe, or a GPU driver)"
        );
    }
    let chosen = args.device.context().ok().map(|c| c.info().index);
    for d in &devices {
        let mark = if Some(d.index) == chosen {
            " (selected)"
        } else {
            ""
        };
        println!("device {}{mark}: {}", d.index, d.name);
        println!("  type                 {}", d.kind);
        println!("  Vulkan               {}", d.api_version);
        println!("  driver               {}", d.driver);
        println!(
            "  subgroup size        {} (min {}, max {})",
            d.subgroup_size, d.min_subgroup_size, d.max_subgroup_size
        );
        println!(
            "  shared memory        {} bytes per workgroup",
            d.max_shared_memory
        );
        println!(
            "  workgroup size       ≤ {} invocations",
            d.max_workgroup_invocations
        );
        println!("  shaderFloat16        {}", d.shader_float16);
        println!("  shaderFloat64        {}", d.shader_float64);
        println!("  16-bit storage       {}", d.storage_16bit);
        println!(
            "  device-local memory  {:.1} GiB",
            d.device_local_bytes as f64 / (1u64 << 30) as f64
        );
        println!("  push descriptors     {}", d.push_descriptor);
        if d.cooperative_matrix.is_empty() {
            println!("  cooperative matrix   none (VK_KHR_cooperative_matrix absent)");
        } else {
            println!(
                "  cooperative matrix   {} shapes:",
                d.cooperative_matrix.len()
            );
            for s in &d.cooperative_matrix {
                let verdict = match nerfpp::nerf::coopmat::refusal(s) {
                    Some(why) => format!("not used: {why}"),
                    None => "usable".to_string(),
                };
                println!(
                    "    {}x{}x{}  A {} B {} C {} -> {}  ({})  {verdict}",
                    s.m, s.n, s.k, s.a, s.b, s.c, s.result, s.scope
                );
            }
        }
        // What `--mlp auto` runs here: cooperative matrices where usable, else the layered MLP
        // where it is the driver's default, else the fused portable kernel.
        let path = match nerfpp::nerf::coopmat::auto_shape(d) {
            Ok(shape) => format!("cooperative matrix fp16, {shape} tiles"),
            Err(_) if nerfpp::nerf::MlpChoice::Auto.layered(d) => {
                "layered fp32 (one straight-line dispatch per layer: this driver's default)".into()
            }
            Err(why) => format!("portable fp32 ({why})"),
        };
        println!("  MLP path (--mlp auto) {path}");
        let t = nerfpp::nerf::MlpTile::default_for(d);
        println!(
            "  portable MLP tile    {} samples x {} outputs, inputs unrolled by {} (--mlp-spt, --mlp-acc, --mlp-unroll)",
            t.spt,
            4 * t.acc,
            t.unroll
        );
    }
    Ok(())
}
