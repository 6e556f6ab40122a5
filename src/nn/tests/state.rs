//! Tests of the networks' state: optimisers and checkpoints.

use super::*;

// ---------------------------------------------------------------------------------------------
// Optimisers

const P0: [f64; 3] = [1.0, -2.0, 0.5];
const G1: [f64; 3] = [0.1, -0.2, 0.0];
const G2: [f64; 3] = [-0.3, 0.05, 0.2];

fn assert_all_close(what: &str, a: &[f64], b: &[f64], tol: f64) {
    for (x, y) in a.iter().zip(b) {
        assert_close(what, *x, *y, tol);
    }
}

#[test]
fn adam_first_two_steps() {
    // By hand (lr 0.01, betas 0.9/0.999, eps 1e-8): step 1 has m_hat = g, v_hat = g^2, so
    // p -= lr g / (|g| + eps), i.e. ~lr sign(g) (and nothing for g = 0); step 2 has
    // m = 0.09 g1 + 0.1 g2, v = 0.000999 g1^2 + 0.001 g2^2, m_hat = m / 0.19,
    // v_hat = v / 0.001999.
    let step1 = [0.990_000_001, -1.990_000_000_5, 0.5];
    let step2 = [
        0.994_941_899_112_006_5,
        -1.985_305_319_110_044_7,
        0.492_558_632_290_382_77,
    ];
    let mut p = P0.to_vec();
    let mut adam = Adam::<f64>::new(3, 0.01);
    adam.step(&mut p, &G1);
    assert_all_close("adam step 1", &p, &step1, 1e-14);
    adam.step(&mut p, &G2);
    assert_all_close("adam step 2", &p, &step2, 1e-14);
    assert_eq!(adam.step_count(), 2);
    // The same in f32, to f32 precision.
    let mut p32: Vec<f32> = P0.iter().map(|&x| x as f32).collect();
    let mut adam32 = Adam::<f32>::new(3, 0.01);
    adam32.step(&mut p32, &G1.map(|g| g as f32));
    adam32.step(&mut p32, &G2.map(|g| g as f32));
    for (a, b) in p32.iter().zip(&step2) {
        assert!((*a as f64 - b).abs() < 1e-6, "{a} vs {b}");
    }
    // A new learning rate applies from the next step.
    adam.set_lr(0.0);
    let before = p.clone();
    adam.step(&mut p, &G2);
    assert_eq!(p, before);
}

#[test]
fn optimiser_moments_of_dead_parameters_do_not_go_subnormal() {
    // One gradient, then zeros (a dead ReLU unit): the moments decay geometrically and must
    // end at exactly 0, never in the slow subnormal range.
    let mut p = [1.0f32; 2];
    let mut adam = Adam::<f32>::new(2, 1e-3);
    let mut rms = RmsProp::<f32>::new(2, 1e-3, 0.99, 1e-5, RmsPropVariant::Torch);
    adam.step(&mut p, &[0.5, -1e-3]);
    rms.step(&mut p, &[0.5, -1e-3]);
    for _ in 0..100_000 {
        adam.step(&mut p, &[0.0, 0.0]);
        rms.step(&mut p, &[0.0, 0.0]);
        let state = adam.m().iter().chain(adam.v()).chain(rms.square_avg());
        assert!(
            state.clone().all(|x| !x.is_subnormal()),
            "{:?}",
            state.collect::<Vec<_>>()
        );
    }
    assert!(
        adam.m()
            .iter()
            .chain(adam.v())
            .chain(rms.square_avg())
            .all(|&x| x == 0.0)
    );
}

#[test]
fn rmsprop_first_two_steps() {
    // Torch (v0 = 0, lr 0.01, alpha 0.99, eps 1e-5): step 1 has v = 0.01 g^2, so
    // p -= 0.01 g / (0.1 |g| + 1e-5), ~0.1 sign(g).
    let torch1 = [0.900_099_900_099_900_2, -1.900_049_975_012_493_7, 0.5];
    let torch2 = [
        0.994_985_679_143_195_9,
        -1.924_406_613_254_786_8,
        0.400_049_975_012_493_8,
    ];
    // TF-like (v0 = 1, eps inside the root): step 1 has v = 0.99 + 0.01 g^2.
    let tf1 = [0.998_995_018_015_522_5, -1.997_990_340_468_025_5, 0.5];
    let tf2 = [
        1.002_023_762_420_695_1,
        -1.998_495_279_961_444,
        0.497_980_220_397_434_17,
    ];
    for (variant, step1, step2) in [
        (RmsPropVariant::Torch, torch1, torch2),
        (RmsPropVariant::TfLike, tf1, tf2),
    ] {
        let mut p = P0.to_vec();
        let mut opt = RmsProp::<f64>::new(3, 0.01, 0.99, 1e-5, variant);
        opt.step(&mut p, &G1);
        assert_all_close(&format!("{variant:?} step 1"), &p, &step1, 1e-14);
        opt.step(&mut p, &G2);
        assert_all_close(&format!("{variant:?} step 2"), &p, &step2, 1e-14);
    }
}

#[test]
fn clip_grad_norm_over_several_vectors() {
    let mut a = [3.0f32, 0.0];
    let mut b = [4.0f32];
    // Joint norm 5: under max_norm nothing changes.
    let norm = clip_grad_norm(&mut [&mut a[..], &mut b[..]], 10.0);
    assert!((norm - 5.0).abs() < 1e-6);
    assert_eq!((a, b), ([3.0, 0.0], [4.0]));
    // Over it, everything is scaled by max_norm / (norm + 1e-6).
    let norm = clip_grad_norm(&mut [&mut a[..], &mut b[..]], 0.5);
    assert!((norm - 5.0).abs() < 1e-6);
    let scale = 0.5 / (5.0 + 1e-6);
    assert!((a[0] - 3.0 * scale as f32).abs() < 1e-7 && (b[0] - 4.0 * scale as f32).abs() < 1e-7);
    let joint = (a[0] * a[0] + b[0] * b[0]).sqrt();
    assert!((joint - 0.5).abs() < 1e-6);
}

// ---------------------------------------------------------------------------------------------
// Checkpoints

#[test]
fn save_load_round_trip_is_bitwise() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("ckpt.safetensors");
    let mut rng = seeded(40);
    let mut net = Mlp::<f32>::new(&[4, 32, 32, 32, 2], Activation::Relu, &mut rng);
    let mut ws = net.workspace(8);
    let x: Vec<f32> = normals(&mut rng, 32).iter().map(|&v| v as f32).collect();
    let mut adam = Adam::<f32>::new(net.n_params(), 1e-3);
    for _ in 0..3 {
        let y = net.forward(&mut ws, &x).to_vec();
        net.backward(&mut ws, &y, GradMode::Overwrite, None);
        let (p, g) = net.params_and_grads_mut();
        adam.step(p, g);
    }
    let mut rms = RmsProp::<f32>::new(net.n_params(), 7e-4, 0.99, 1e-5, RmsPropVariant::TfLike);
    let n_params = net.n_params();
    rms.step(net.params_mut(), &vec![0.25; n_params]);
    let rng_state: [u64; 4] = [u64::MAX, 1, 0xdead_beef, 42];

    let mut store = TensorStore::new();
    net.save_to(&mut store, "policy");
    adam.save_to(&mut store, "policy_optim");
    rms.save_to(&mut store, "a2c_optim");
    store.insert::<u64>("rng", &[4], &rng_state);
    store.set_metadata("step", "12345");
    store.save(&path).expect("save");
    // Atomic write: nothing but the checkpoint is left in the directory.
    let files: Vec<_> = std::fs::read_dir(dir.path()).expect("read dir").collect();
    assert_eq!(files.len(), 1);

    let loaded = TensorStore::load(&path).expect("load");
    assert_eq!(loaded.shape("policy.0.weight"), Some(&[32usize, 4][..]));
    assert_eq!(loaded.shape("policy.6.bias"), Some(&[2usize][..]));
    assert_eq!(loaded.metadata("step"), Some("12345"));
    let mut net2 = Mlp::<f32>::zeros(net.sizes(), Activation::Relu);
    net2.load_from(&loaded, "policy").expect("load net");
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(net2.params()), bits(net.params()));
    let net3 = Mlp::<f32>::from_store(&loaded, "policy").expect("rebuild net");
    assert_eq!(net3.sizes(), net.sizes());
    assert_eq!(net3.activation(), Activation::Relu);
    assert_eq!(bits(net3.params()), bits(net.params()));
    let mut adam2 = Adam::<f32>::new(net.n_params(), 1e-3);
    adam2.load_from(&loaded, "policy_optim").expect("load adam");
    assert_eq!(adam2, adam);
    let mut rms2 = RmsProp::<f32>::new(net.n_params(), 7e-4, 0.99, 1e-5, RmsPropVariant::TfLike);
    rms2.load_from(&loaded, "a2c_optim").expect("load rmsprop");
    assert_eq!(rms2, rms);
    assert_eq!(loaded.get::<u64>("rng", &[4]).expect("rng"), rng_state);
}

#[test]
fn store_errors_name_the_file_and_tensor() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("net.safetensors");
    let net = Mlp::<f32>::new(&[4, 8, 1], Activation::Tanh, &mut seeded(41));
    let mut store = TensorStore::new();
    net.save_to(&mut store, "gate");
    store.save(&path).expect("save");
    let loaded = TensorStore::load(&path).expect("load");

    let mut wider = Mlp::<f32>::zeros(&[5, 8, 1], Activation::Tanh);
    let err = wider
        .load_from(&loaded, "gate")
        .expect_err("shape mismatch")
        .to_string();
    assert!(
        err.contains("net.safetensors") && err.contains("gate.0.weight"),
        "{err}"
    );
    assert!(err.contains("[8, 5]") && err.contains("[8, 4]"), "{err}");

    let err = wider
        .load_from(&loaded, "q1")
        .expect_err("missing")
        .to_string();
    assert!(err.contains("'q1.0.weight' is missing"), "{err}");

    let err = loaded
        .get::<u64>("gate.0.bias", &[8])
        .expect_err("dtype")
        .to_string();
    assert!(
        err.contains("gate.0.bias") && err.contains("U64") && err.contains("F32"),
        "{err}"
    );

    let missing = dir.path().join("nope.safetensors");
    let err = TensorStore::load(&missing)
        .expect_err("no file")
        .to_string();
    assert!(err.contains("nope.safetensors"), "{err}");

    std::fs::write(&missing, b"not a checkpoint").expect("write");
    let err = TensorStore::load(&missing)
        .expect_err("garbage")
        .to_string();
    assert!(
        err.contains("nope.safetensors") && err.contains("safetensors"),
        "{err}"
    );

    let err = store
        .save(dir.path().join("no_such_dir").join("x.safetensors"))
        .expect_err("no dir");
    assert!(err.to_string().contains("x.safetensors"), "{err}");
}

#[test]
fn training_resumed_from_a_checkpoint_continues_bitwise() {
    // Train 3 Adam steps, checkpoint, then 3 more both in the original and in a copy rebuilt
    // from the file: the parameters must agree bit for bit.
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("resume.safetensors");
    let mut rng = seeded(42);
    let sizes = [4, 16, 16, 1];
    let x: Vec<f32> = normals(&mut rng, 8 * 4).iter().map(|&v| v as f32).collect();
    let target: Vec<f32> = normals(&mut rng, 8).iter().map(|&v| v as f32).collect();
    let mut grad = vec![0.0f32; 8];
    let train = |net: &mut Mlp<f32>, adam: &mut Adam<f32>, grad: &mut [f32], steps: usize| {
        let mut ws = net.workspace(8);
        for _ in 0..steps {
            let y = net.forward(&mut ws, &x);
            mse(y, &target, Some(&mut *grad));
            net.backward(&mut ws, grad, GradMode::Overwrite, None);
            let (p, g) = net.params_and_grads_mut();
            adam.step(p, g);
        }
    };
    let mut net = Mlp::<f32>::new(&sizes, Activation::Tanh, &mut rng);
    let mut adam = Adam::<f32>::new(net.n_params(), 1e-2);
    train(&mut net, &mut adam, &mut grad, 3);
    let mut store = TensorStore::new();
    net.save_to(&mut store, "v");
    adam.save_to(&mut store, "v_optim");
    store.save(&path).expect("save");

    let loaded = TensorStore::load(&path).expect("load");
    let mut net2 = Mlp::<f32>::from_store(&loaded, "v").expect("net");
    let mut adam2 = Adam::<f32>::new(net2.n_params(), 1e-2);
    adam2.load_from(&loaded, "v_optim").expect("adam");
    train(&mut net, &mut adam, &mut grad, 3);
    train(&mut net2, &mut adam2, &mut grad, 3);
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(net2.params()), bits(net.params()));

    // A checkpoint whose metadata does not describe a network says so.
    let mut broken = TensorStore::new();
    net.save_to(&mut broken, "v");
    broken.set_metadata("v.sizes", "4,x,1");
    let err = Mlp::<f32>::from_store(&broken, "v")
        .expect_err("bad sizes")
        .to_string();
    assert!(err.contains("v.sizes") && err.contains("4,x,1"), "{err}");
}

#[test]
fn saved_bytes_do_not_depend_on_metadata_order() {
    // The metadata goes through a HashMap inside safetensors; the header is canonicalised.
    let dir = tempfile::tempdir().expect("tempdir");
    let mut store = TensorStore::new();
    for i in 0..32 {
        store.set_metadata(&format!("key{i}"), &format!("value {i}"));
    }
    store.insert("w", &[2], &[1.0f32, 2.0]);
    let bytes: Vec<Vec<u8>> = (0..4)
        .map(|k| {
            let path = dir.path().join(format!("s{k}.safetensors"));
            store.save(&path).expect("save");
            std::fs::read(&path).expect("read")
        })
        .collect();
    assert!(bytes.windows(2).all(|w| w[0] == w[1]), "saves differ");
    let back = TensorStore::load(dir.path().join("s0.safetensors")).expect("load");
    assert_eq!(back.metadata("key17"), Some("value 17"));
}
