//! Faults in the middle of running work: a GPU timeout, a wait that times out on running
//! work, a device lost mid-frame or mid-step — each ends at once, clearly, and keeps the run.

use super::*;

#[test]
fn a_gpu_timeout_abandons_the_work_without_freeing_it() {
    let Some(test_ctx) = gpu() else { return };
    drop(test_ctx);
    // In process: the wait times out, the device is marked faulted, nothing is freed.
    let desc = nerfpp::gpu::ContextDesc {
        validation: true,
        timeout: std::time::Duration::from_nanos(1),
        ..Default::default()
    };
    let ctx = nerfpp::gpu::Context::new(&desc).expect("context");
    let model = nerfpp::model::Model::load(&fixture("nerfnet_tiny.safetensors")).expect("model");
    let opts = nerfpp::nerf::RenderOptions::default();
    let cam = nerfpp::rays::Camera {
        width: 64,
        height: 64,
        intrinsics: nerfpp::scene::geometry::pinhole(64.0, 64.0, 32.0, 32.0),
        c2w: [
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, -0.5],
            [0.0, 0.0, 0.0, 1.0],
        ],
    };
    let err = nerfpp::nerf::Renderer::new(&ctx, &model, &opts)
        .and_then(|mut r| r.render(&cam.rays(1e-4), &opts).map(|_| ()))
        .expect_err("a 1 ns wait times out");
    assert!(
        matches!(err, nerfpp::nerf::RenderError::Gpu(ref e) if e.is_fault()),
        "{err}"
    );
    assert!(ctx.fault().is_some());
    let (objects, _) = ctx.leaked();
    assert!(
        objects > 0,
        "the tile buffers the GPU may still use are left allocated"
    );
    assert_eq!(ctx.canary().errors(), 0, "{:?}", ctx.canary().messages());
    drop(ctx);
    // Through the CLI: a clear error, no hang, no panic.
    let root = tmp_dir("faults", "timeout");
    let data = root.join("scene");
    scene(&data, 32, 24);
    let o = render(
        &data,
        &root.join("r"),
        &[],
        &[("NERFPP_GPU_TIMEOUT_S", "0.000000001")],
    );
    fails_with(&o, &["did not finish within", "NERFPP_GPU_TIMEOUT_S"]);
    let _ = std::fs::remove_dir_all(&root);
}

/// Runs `c` to its end, failing the test (and killing it) if it takes longer than `limit`: a
/// hang is a failure, not a stuck suite.
fn output_within(mut c: std::process::Command, limit: std::time::Duration) -> Output {
    use std::io::Read as _;
    let mut child = c
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("spawns");
    let mut err_pipe = child.stderr.take().expect("piped");
    let mut out_pipe = child.stdout.take().expect("piped");
    let err_reader = std::thread::spawn(move || {
        let mut v = Vec::new();
        let _ = err_pipe.read_to_end(&mut v);
        v
    });
    let out_reader = std::thread::spawn(move || {
        let mut v = Vec::new();
        let _ = out_pipe.read_to_end(&mut v);
        v
    });
    let t = std::time::Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().expect("status") {
            break s;
        }
        if t.elapsed() > limit {
            let _ = child.kill();
            panic!("no exit within {limit:?}: a hang");
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    };
    Output {
        status,
        stdout: out_reader.join().expect("stdout"),
        stderr: err_reader.join().expect("stderr"),
    }
}

/// A frame of `side`² rays in one tile of the tiny model, and how long the GPU takes for it.
fn one_tile_frame(
    side: usize,
) -> (
    nerfpp::model::Model,
    nerfpp::rays::Rays,
    nerfpp::nerf::RenderOptions,
) {
    let model = nerfpp::model::Model::load(&fixture("nerfnet_tiny.safetensors")).expect("model");
    let opts = nerfpp::nerf::RenderOptions {
        tile_rays: side * side,
        ..Default::default()
    };
    let cam = nerfpp::rays::Camera {
        width: side,
        height: side,
        intrinsics: nerfpp::scene::geometry::pinhole(
            side as f64,
            side as f64,
            side as f64 / 2.0,
            side as f64 / 2.0,
        ),
        c2w: [
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, -0.5],
            [0.0, 0.0, 0.0, 1.0],
        ],
    };
    (model, cam.rays(1e-4), opts)
}

#[test]
fn a_wait_that_times_out_on_running_work_ends_at_once_without_waiting_for_it() {
    let Some(test_ctx) = gpu() else { return };
    drop(test_ctx);
    let (model, rays, opts) = one_tile_frame(256);
    // How long the one tile takes on this device, waited for in full.
    let ctx = nerfpp::gpu::Context::new(&nerfpp::gpu::ContextDesc {
        validation: true,
        ..Default::default()
    })
    .expect("context");
    let mut r = nerfpp::nerf::Renderer::new(&ctx, &model, &opts).expect("renderer");
    r.render(&rays, &opts).expect("warm-up");
    let t = std::time::Instant::now();
    r.render(&rays, &opts).expect("renders");
    let full = t.elapsed();
    drop(r);
    drop(ctx);
    // A timeout of a fifth of it: the wait gives up while the dispatch still runs, and the
    // error, the renderer's drop and the device's drop all come before the GPU is done.
    let ctx = nerfpp::gpu::Context::new(&nerfpp::gpu::ContextDesc {
        validation: true,
        timeout: full / 5,
        ..Default::default()
    })
    .expect("context");
    let mut r = nerfpp::nerf::Renderer::new(&ctx, &model, &opts).expect("renderer");
    let t = std::time::Instant::now();
    let err = r.render(&rays, &opts).expect_err("times out");
    assert!(
        matches!(err, nerfpp::nerf::RenderError::Gpu(ref e) if e.is_fault()),
        "{err}"
    );
    assert_eq!(ctx.canary().errors(), 0, "{:?}", ctx.canary().messages());
    drop(r);
    drop(ctx);
    let ended = t.elapsed();
    assert!(
        ended.as_secs_f64() < 0.7 * full.as_secs_f64(),
        "the timeout and the drops took {ended:?}, the dispatch {full:?}: something waited for the running work"
    );
}

#[test]
fn a_device_lost_mid_frame_or_mid_step_ends_clearly_and_keeps_the_run() {
    if gpu().is_none() {
        return;
    }
    let root = tmp_dir("faults", "inflight");
    let data = root.join("scene");
    scene(&data, 32, 24);
    std::fs::write(root.join("cfg.json"), CFG).expect("cfg");
    // Mid-frame: a frame of several tiles; the wait for its third reports the device lost
    // while tiles are in flight.
    let out = root.join("r");
    let mut c = render_path_cmd(&data, &out);
    c.args(["--tile-rays", "128"])
        .env("NERFPP_INJECT_DEVICE_LOST", "after:3");
    let o = output_within(c, std::time::Duration::from_secs(120));
    fails_with(&o, &["device was lost", "after:N"]);
    // No half-written frame, no temporary file left behind.
    for e in std::fs::read_dir(&out).expect("out").flatten() {
        let n = e.file_name().to_string_lossy().into_owned();
        assert!(!n.ends_with(".png") && !n.ends_with(".tmp"), "left {n}");
    }
    // Mid-step: a run with a committed checkpoint, then a step of several chunks whose
    // submissions are in flight when the device is lost.
    let run = root.join("run");
    let o = output_within(
        {
            let mut c = nerfpp_cmd();
            c.args(train_args(&root, &run, &["--iters", "2"]));
            c
        },
        std::time::Duration::from_secs(300),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let manifest = std::fs::read(run.join("checkpoint.json")).expect("manifest");
    let o = output_within(
        {
            let mut c = nerfpp_cmd();
            c.args(train_args(
                &root,
                &run,
                &["--iters", "6", "--resume", "--train-chunk", "16"],
            ))
            .env("NERFPP_INJECT_DEVICE_LOST", "after:6");
            c
        },
        std::time::Duration::from_secs(300),
    );
    fails_with(&o, &["device was lost"]);
    // The run folder is intact: a committed checkpoint (the one before or a later one) that
    // resumes.
    let now = std::fs::read(run.join("checkpoint.json")).expect("manifest");
    let step = |m: &[u8]| {
        serde_json::from_slice::<serde_json::Value>(m).expect("json")["step"]
            .as_u64()
            .expect("step")
    };
    assert!(step(&now) >= step(&manifest));
    let o = output_within(
        {
            let mut c = nerfpp_cmd();
            c.args(train_args(&root, &run, &["--iters", "6", "--resume"]));
            c
        },
        std::time::Duration::from_secs(300),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let _ = std::fs::remove_dir_all(&root);
}
