//! One source of truth per shader/host interface: every `#[repr(C)]` struct of `src/abi/`
//! (generated from the GLSL headers by build/abi.rs) must have the member offsets and size the
//! compiled SPIR-V declares (reflected by build.rs): Rust's `repr(C)` and std430 agree.

use std::mem::{offset_of, size_of};

use nerfpp::abi::render::*;
use nerfpp::kernels::{DescriptorKind, KERNELS};

fn check(name: &str, size: usize, members: &[(&str, usize)]) {
    let mut seen = 0;
    for k in KERNELS {
        for s in k.structs.iter().filter(|s| s.name == name) {
            seen += 1;
            assert_eq!(
                s.members.len(),
                members.len(),
                "{name} in {}: member count",
                k.name
            );
            for ((gname, goff), (rname, roff)) in s.members.iter().zip(members) {
                assert_eq!(gname, rname, "{name} in {}: member order", k.name);
                assert_eq!(
                    *goff as usize, *roff,
                    "{name}.{gname} in {}: GLSL offset {goff}, Rust {roff}",
                    k.name
                );
            }
            assert_eq!(
                s.extent as usize, size,
                "{name} in {}: GLSL extent {} vs Rust size {size}",
                k.name, s.extent
            );
        }
    }
    assert!(seen > 0, "struct {name} appears in no kernel");
}

macro_rules! layout {
    ($t:ty, [$($f:ident),*]) => {
        check(stringify!($t), size_of::<$t>(), &[$((stringify!($f), offset_of!($t, $f))),*])
    };
}

#[test]
fn abi_structs_match_spirv() {
    layout!(RayIn, [origin_near, dir]);
    layout!(LayerDesc, [w_off, b_off, n_in, n_out]);
    layout!(
        NetDesc,
        [
            layers,
            n_base,
            width,
            pos_freqs,
            dir_freqs,
            skip_mask,
            pos_dim,
            pos_embed_dim,
            dir_embed_dim
        ]
    );
    layout!(RayOut, [rgb_lambda, fg_rgb_depth, bg_rgb_depth, far_sums]);
    // The push-constant structs, from their member lists (generated from the header).
    for (name, members, size) in PUSH_STRUCTS.iter().chain(nerfpp::abi::layer::PUSH_STRUCTS) {
        check(name, *size, members);
    }
}

/// The limits the header defines (`#define` in glsl/abi/render.glsl) are the host's constants
/// (generated from it by build/abi.rs; read here by a parse of their own), and the header
/// defines no limit the host does not know.
#[test]
fn abi_constants_match_the_glsl_header() {
    let header = include_str!("../glsl/abi/render.glsl");
    let defines = header_defines(header);
    let rust = [
        ("MAX_WIDTH", MAX_WIDTH),
        ("MAX_POS_EMBED", MAX_POS_EMBED),
        ("MAX_DIR_EMBED", MAX_DIR_EMBED),
        ("MAX_LAYERS", MAX_LAYERS),
        ("MAX_SAMPLES", MAX_SAMPLES),
        ("LIVE_IDS", LIVE_IDS),
        ("MAX_GROUPS_X", MAX_GROUPS_X),
        ("MAX_UNROLLED_WIDTH", MAX_UNROLLED_WIDTH),
        ("MAX_UNROLLED_SPT", MAX_UNROLLED_SPT),
        ("MAX_UNROLLED_WEIGHTS", MAX_UNROLLED_WEIGHTS),
        ("BWD_COOPMAT_TILE_M", BWD_COOPMAT_TILE_M),
        ("WGRAD_COOPMAT_TM", WGRAD_COOPMAT_TM),
        ("WGRAD_COOPMAT_TN", WGRAD_COOPMAT_TN),
        ("WGRAD_COOPMAT_MAX_SUB", WGRAD_COOPMAT_MAX_SUB),
    ];
    for (name, value) in &defines {
        let host = rust.iter().find(|(n, _)| n == name);
        assert_eq!(
            host.map(|(_, v)| *v),
            Some(*value),
            "#define {name} {value}: host constant"
        );
    }
    assert_eq!(defines.len(), rust.len(), "header defines {defines:?}");
}

#[test]
fn every_kernel_has_a_table_entry_with_bindings_and_push_constants() {
    let expect: &[(&str, &[&str], u32)] = &[
        (
            "sample_fg",
            &["rays", "z_prev", "w_prev", "z_out", "far", "prev_out"],
            32,
        ),
        ("sample_bg", &["z_prev", "w_prev", "z_out", "prev_out"], 32),
        (
            "mlp_fwd_fg",
            &["rays", "z", "params", "nets", "raw", "live"],
            32,
        ),
        (
            "mlp_fwd_bg",
            &["rays", "z", "params", "nets", "raw", "live"],
            32,
        ),
        (
            "cull_fg",
            &["rays", "z", "raw", "live", "occ", "trans", "mask"],
            48,
        ),
        (
            "cull_bg",
            &["rays", "z", "raw", "live", "occ", "spent", "trans", "mask"],
            48,
        ),
        ("march_fg", &["rays", "far", "z", "raw", "trans"], 16),
        (
            "composite_fwd",
            &[
                "rays", "far", "fg_z", "bg_z", "fg_raw", "bg_raw", "result", "fg_w", "bg_w",
            ],
            16,
        ),
    ];
    for (name, bindings, push) in expect {
        let k = nerfpp::kernels::kernel(name).unwrap_or_else(|| panic!("kernel {name} missing"));
        let got: Vec<&str> = k.bindings.iter().map(|b| b.name).collect();
        assert_eq!(&got, bindings, "{name}: bindings (in binding order)");
        assert!(
            k.bindings
                .iter()
                .all(|b| b.kind == DescriptorKind::Storage && b.set == 0),
            "{name}: storage buffers in set 0"
        );
        assert_eq!(k.push_constant_size, *push, "{name}: push constants");
        assert_eq!(k.local_size, [64, 1, 1], "{name}: local size");
        assert!(
            k.spirv.len() > 100 && k.spirv[..4] == [0x03, 0x02, 0x23, 0x07],
            "{name}: SPIR-V magic"
        );
    }
    // Inputs are readonly, outputs writable: what the descriptor layout and barriers rely on.
    let ro = |k: &str, b: &str| {
        nerfpp::kernels::kernel(k)
            .and_then(|k| k.bindings.iter().find(|x| x.name == b))
            .map(|x| x.readonly)
    };
    assert_eq!(ro("mlp_fwd_fg", "params"), Some(true));
    assert_eq!(ro("mlp_fwd_fg", "raw"), Some(false));
    assert_eq!(ro("composite_fwd", "result"), Some(false));
    assert_eq!(ro("cull_fg", "live"), Some(false));
    // Training gathers the segments' decisions from the mask (CullPush.from_mask).
    assert_eq!(ro("cull_fg", "mask"), Some(false));
    assert_eq!(ro("mlp_fwd_fg", "live"), Some(true));
}

mod common;

/// Every kernel's push block has its Rust twin (what each dispatch checks, listed here once).
#[test]
fn every_push_block_has_a_rust_twin_with_the_same_members() {
    for k in KERNELS {
        let Some(name) = k.push_struct else {
            assert_eq!(
                k.push_constant_size, 0,
                "{}: push constants without a struct",
                k.name
            );
            continue;
        };
        let (_, members, _) = PUSH_STRUCTS
            .iter()
            .chain(nerfpp::abi::layer::PUSH_STRUCTS)
            .find(|(n, _, _)| *n == name)
            .unwrap_or_else(|| panic!("{}: push struct {name} has no PushConstants type", k.name));
        let layout = k.struct_layout(name).expect("reflected");
        let glsl: Vec<(&str, usize)> = layout
            .members
            .iter()
            .map(|(n, o)| (*n, *o as usize))
            .collect();
        assert_eq!(glsl, members.to_vec(), "{}: {name}", k.name);
    }
}

/// Specialisation constants are set by name: a name no permutation declares is an error.
#[test]
fn specialisation_constants_are_named_and_checked() {
    let Some(ctx) = common::gpu() else { return };
    assert_eq!(
        nerfpp::kernels::k::MLP_FWD_FG.spec_id("SPT"),
        Some(0),
        "reflected from the SPIR-V"
    );
    let err = nerfpp::gpu::Pipeline::new(&ctx, nerfpp::kernels::k::MLP_FWD_FG, &[("SPTT", 2)])
        .err()
        .expect("a typo is refused");
    assert!(err.to_string().contains("SPTT"), "{err}");
    // ROBUST is compiled out of the foreground permutation but declared by the source: accepted.
    nerfpp::gpu::Pipeline::new(&ctx, nerfpp::kernels::k::MLP_FWD_FG, &[("ROBUST", 1)])
        .expect("builds");
}

/// Barriers only between dependent commands: two fills of different buffers need none between
/// them; a copy that reads one of them does.
#[test]
fn barriers_separate_dependent_commands_only() {
    let Some(ctx) = common::gpu() else { return };
    use nerfpp::gpu::{Buffer, Memory, Recorder};
    let a = Buffer::new(&ctx, "a", 64, Memory::Device).expect("a");
    let b = Buffer::new(&ctx, "b", 64, Memory::Device).expect("b");
    let c = Buffer::new(&ctx, "c", 64, Memory::Device).expect("c");
    let mut rec = Recorder::new(&ctx).expect("recorder");
    rec.fill(&a, 64, 7, "fill a");
    rec.fill(&b, 64, 9, "fill b");
    assert_eq!(
        rec.barrier_counts(),
        (0, 2),
        "independent fills: no barrier"
    );
    rec.copy(&a, &c, 64, "a to c");
    assert_eq!(
        rec.barrier_counts(),
        (1, 2),
        "the copy reads what a fill wrote"
    );
    rec.fill(&b, 64, 1, "fill b again");
    assert_eq!(
        rec.barrier_counts(),
        (1, 3),
        "b was written before the last barrier"
    );
    rec.fill(&c, 64, 3, "overwrite c");
    assert_eq!(rec.barrier_counts(), (2, 3), "write after write");
    rec.finish().expect("runs");
    assert_eq!(c.download::<u32>(16).expect("c"), vec![3; 16]);
    assert_eq!(b.download::<u32>(16).expect("b"), vec![1; 16]);
}

/// The layered MLP's header (glsl/abi/layer.glsl) defines the limits the host uses.
#[test]
fn layer_abi_constants_match_the_glsl_header() {
    let header = include_str!("../glsl/abi/layer.glsl");
    let defines = header_defines(header);
    assert_eq!(
        defines,
        [("MAX_SLICE_ARGS", nerfpp::abi::layer::MAX_SLICE_ARGS)],
        "every limit of glsl/abi/layer.glsl, as the host has it"
    );
}

/// The integer `#define`s of a GLSL header (name, value), parsed on their own.
fn header_defines(header: &str) -> Vec<(&str, usize)> {
    header
        .lines()
        .filter_map(|l| {
            let mut w = l.strip_prefix("#define ")?.split_whitespace();
            let (name, value) = (w.next()?, w.next()?);
            Some((name, value.trim_end_matches('u').parse().ok()?))
        })
        .collect()
}
