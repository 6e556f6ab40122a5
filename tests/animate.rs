//! `ssac animate`: valid GIFs with the expected frame count, size and real-time delays.

mod common;

use common::{fails_with, ok, path, read_gif};

#[test]
fn acrobot_animation_has_one_frame_per_50_ms_at_real_time() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("sub").join("energy.gif");
    let text = ok(&[
        "animate",
        "--controller",
        "energy",
        "--init=-1.5707963267948966,0,0,0",
        "--steps",
        "10",
        "--size",
        "120",
        "--out",
        path(&out),
    ]);
    assert!(text.contains("41 frames"), "{text}");
    let gif = read_gif(&out);
    // 10 agent steps x 20 substeps of 10 ms: the initial state plus a frame every 5 substeps.
    assert_eq!((gif.width, gif.height, gif.frames), (120, 120, 41));
    assert!(gif.delays.iter().all(|&d| d == 5), "{:?}", gif.delays);
    assert_eq!(
        gif.total_delay_cs - 5,
        200,
        "2 s of simulated time take 2 s"
    );
}

#[test]
fn slow_motion_and_the_pendulum() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("lqr.gif");
    ok(&[
        "animate",
        "--controller",
        "lqr",
        "--init=1.5,0.1,0,0",
        "--steps",
        "2",
        "--speed",
        "0.5",
        "--size",
        "64",
        "--out",
        path(&out),
    ]);
    let gif = read_gif(&out);
    assert_eq!(gif.frames, 9);
    assert!(gif.delays.iter().all(|&d| d == 10), "{:?}", gif.delays);

    let out = tmp.path().join("pendulum.gif");
    ok(&[
        "animate",
        "--env",
        "pendulum",
        "--controller",
        "zero",
        "--init=3,0",
        "--steps",
        "20",
        "--size",
        "80",
        "--out",
        path(&out),
    ]);
    let gif = read_gif(&out);
    // Pendulum-v1 steps 0.05 s: one frame per step plus the final state.
    assert_eq!((gif.width, gif.frames), (80, 21));
    assert!(gif.delays.iter().all(|&d| d == 5), "{:?}", gif.delays);
}

#[test]
fn chain_systems_animate_at_their_own_timing_and_refuse_what_does_not_apply() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("double.gif");
    let text = ok(&[
        "animate",
        "--env",
        "double-cartpole",
        "--controller",
        "lqr",
        "--init=0.1,0.1,-0.1,0,0,0",
        "--steps",
        "20",
        "--size",
        "96",
        "--out",
        path(&out),
    ]);
    // 20 agent steps x 5 substeps of 10 ms: the initial state plus a frame every 5 substeps.
    let gif = read_gif(&out);
    assert_eq!((gif.width, gif.height, gif.frames), (96, 96, 21), "{text}");
    assert!(gif.delays.iter().all(|&d| d == 5), "{:?}", gif.delays);
    assert!(text.contains("lqr on double-cartpole"), "{text}");

    let out = tmp.path().join("pendubot.gif");
    ok(&[
        "animate",
        "--env",
        "pendubot-realaigym",
        "--controller",
        "zero",
        "--steps",
        "4",
        "--size",
        "64",
        "--out",
        path(&out),
    ]);
    // 4 agent steps x 25 substeps of 2 ms = 0.2 s: the initial state and four frames.
    assert_eq!(read_gif(&out).frames, 5);

    let o = path(&out);
    fails_with(
        &[
            "animate",
            "--env",
            "cartpole",
            "--controller",
            "energy",
            "--out",
            o,
        ],
        "lqr or zero",
    );
    fails_with(
        &[
            "animate",
            "--env",
            "cartpole",
            "--controller",
            "zero",
            "--init=0,0,0",
            "--out",
            o,
        ],
        "expected 4 comma-separated numbers x,phi1,xdot,phi1dot",
    );
    fails_with(
        &[
            "animate",
            "--env",
            "nosuch",
            "--controller",
            "zero",
            "--out",
            o,
        ],
        "unknown system",
    );
    // --set env.FIELD is the system's own field (the acrobot's names are refused).
    ok(&[
        "animate",
        "--env",
        "cartpole",
        "--set",
        "env.u_max=5",
        "--controller",
        "zero",
        "--steps",
        "1",
        "--size",
        "32",
        "--out",
        o,
    ]);
    fails_with(
        &[
            "animate",
            "--env",
            "cartpole",
            "--set",
            "env.max_torque=5",
            "--controller",
            "zero",
            "--out",
            o,
        ],
        "u_max",
    );
}

#[test]
fn bad_arguments_are_refused() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("x.gif");
    let o = path(&out);
    fails_with(
        &["animate", "--controller", "zero", "--size", "4", "--out", o],
        "--size",
    );
    fails_with(
        &[
            "animate",
            "--controller",
            "zero",
            "--speed",
            "0",
            "--out",
            o,
        ],
        "speed",
    );
    fails_with(
        &[
            "animate",
            "--env",
            "pendulum",
            "--controller",
            "energy",
            "--out",
            o,
        ],
        "acrobot controller",
    );
    fails_with(
        &["animate", "--controller", "zero", "--init=1,2", "--out", o],
        "expected 4",
    );
}
