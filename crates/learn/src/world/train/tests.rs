use super::*;
use crate::world::eval::rollout;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};

/// A road band with a 3×3 vehicle moving one pixel right per frame, starting at column `x0`.
fn scene(x0: usize, frames: usize, s: usize) -> Vec<Vec<f32>> {
    (0..frames)
        .map(|t| {
            let mut f = vec![0.0f32; 3 * s * s];
            for i in 0..s {
                for j in 0..s {
                    let road = (5..11).contains(&i);
                    f[i * s + j] = f32::from(u8::from(road));
                    f[2 * s * s + i * s + j] = f32::from(u8::from(!road));
                }
            }
            for i in 6..9 {
                for j in x0 + t..x0 + t + 3 {
                    f[s * s + i * s + j] = 1.0;
                }
            }
            f
        })
        .collect()
}

fn tmpdir(tag: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("tarmac-world-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn tiny_config(channels: usize) -> WorldModelConfig {
    WorldModelConfig {
        channels: ["road", "vehicles", "offroad", "lane_markings"][..channels]
            .iter()
            .map(|s| s.to_string())
            .collect(),
        size: 16,
        meters_per_pixel: 2.4,
        context: 2,
        width: 4,
        latent: 2,
        persistence_logit: 0.0,
        transport: 0,
        motion_lag: 0,
        velocity_anchor: None,
    }
}

/// A model directory whose weights do not fit its `world.json` (here: a checkpoint of a
/// 3-channel model under a 4-channel architecture), a corrupted weights file and a wrong format
/// tag each give an error naming the file.
#[test]
fn mismatched_or_corrupted_model_files_are_refused() {
    let device = Device::flex();
    let dir = tmpdir("bad-model");
    let three = WorldModel::new(&tiny_config(3), &device, 0).unwrap();
    let bytes = model_to_safetensors_tagged(&three, WORLD_MODEL_FORMAT).unwrap();
    let spec = WindowSpec {
        context: 2,
        horizon: 2,
        stride: 1,
        channels: vec![0, 1, 2, 3],
        compensate: true,
    };
    write_model_dir(
        &dir,
        &tiny_config(4),
        &WorldTrainConfig::default(),
        &spec,
        &bytes,
    )
    .unwrap();
    let err = WorldModelFile::load(&dir, &device).unwrap_err().to_string();
    assert!(err.contains("world.safetensors"), "{err}");
    // Consistent files load.
    write_model_dir(
        &dir,
        &tiny_config(3),
        &WorldTrainConfig::default(),
        &spec,
        &bytes,
    )
    .unwrap();
    assert!(WorldModelFile::load(&dir, &device).is_ok());
    // A flipped byte in the weights.
    let mut bad = bytes.clone();
    let k = bad.len() / 2;
    bad[k] ^= 0xff;
    std::fs::write(dir.join("world.safetensors"), &bad).unwrap();
    let err = WorldModelFile::load(&dir, &device).unwrap_err().to_string();
    assert!(
        err.contains("checksum") && err.contains("world.safetensors"),
        "{err}"
    );
    // A file of another kind.
    let json = std::fs::read_to_string(dir.join("world.json")).unwrap();
    std::fs::write(
        dir.join("world.json"),
        json.replace(WORLD_MODEL_FORMAT, "tarmac.ego.v1"),
    )
    .unwrap();
    let err = WorldModelFile::load(&dir, &device).unwrap_err().to_string();
    assert!(
        err.contains("world.json") && err.contains("format"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// Weights that are NaN under a matching checksum, and a `world.json` whose architecture asks
/// for more than a machine holds, are errors naming the file, not a model that evaluates to
/// nothing or an allocation abort.
#[test]
fn nan_weights_and_huge_architectures_are_refused() {
    let device = Device::flex();
    let dir = tmpdir("nan-model");
    let model = WorldModel::new(&tiny_config(3), &device, 0).unwrap();
    let mut bytes = model_to_safetensors_tagged(&model, WORLD_MODEL_FORMAT).unwrap();
    let spec = WindowSpec {
        context: 2,
        horizon: 2,
        stride: 1,
        channels: vec![0, 1, 2],
        compensate: true,
    };
    // The data section starts after the 8-byte header length and the JSON header; its first
    // four bytes are the first element of the first (f32) tensor.
    let header = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    bytes[8 + header..12 + header].copy_from_slice(&f32::NAN.to_le_bytes());
    write_model_dir(
        &dir,
        &tiny_config(3),
        &WorldTrainConfig::default(),
        &spec,
        &bytes,
    )
    .unwrap();
    let err = WorldModelFile::load(&dir, &device).unwrap_err().to_string();
    assert!(
        err.contains("world.safetensors") && err.contains("not a finite number"),
        "{err}"
    );
    // The checksum covers the weights, not the architecture: a width of 1e7 is refused
    // before any tensor is allocated.
    let json = std::fs::read_to_string(dir.join("world.json")).unwrap();
    let huge = json.replacen("\"width\": 4", "\"width\": 10000000", 1);
    assert_ne!(huge, json);
    std::fs::write(dir.join("world.json"), huge).unwrap();
    let err = WorldModelFile::load(&dir, &device).unwrap_err().to_string();
    assert!(
        err.contains("world.json") && err.contains("`width` is 10000000; at most 256"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// Sizes that would not fit any machine are refused when the configuration is read.
#[test]
fn configs_asking_for_too_much_memory_are_refused_by_name() {
    let dir = tmpdir("huge-config");
    for (text, needle) in [
        (
            "batch_size = 100000\n",
            "`batch_size` is 100000; at most 4096",
        ),
        ("width = 100000\n", "`width` is 100000; at most 256"),
        ("horizon = 1000000\n", "`horizon` is 1000000"),
    ] {
        let p = dir.join("huge.toml");
        std::fs::write(&p, text).unwrap();
        let err = WorldTrainConfig::from_toml_file(&p)
            .unwrap_err()
            .to_string();
        assert!(err.contains("huge.toml") && err.contains(needle), "{err}");
    }
    // Each size within its limit, their product beyond any machine.
    let ds = moving_vehicle_dataset(16);
    let wide = WorldTrainConfig {
        batch_size: crate::limits::MAX_BATCH_SIZE,
        width: crate::limits::MAX_WORLD_WIDTH,
        context: crate::limits::MAX_HORIZON,
        horizon: crate::limits::MAX_HORIZON,
        ..WorldTrainConfig::default()
    };
    wide.validate().unwrap();
    let mcfg = model_config(&wide, &ds);
    let gib = 1u64 << 30;
    let err = batch_fits(&wide, &mcfg, 24 * gib).unwrap_err();
    assert!(
        err.starts_with(
            "a batch of 4096 windows of 256 frames of 16² px at width 256 needs at least"
        ),
        "{err}"
    );
    assert!(batch_fits(&WorldTrainConfig::default(), &mcfg, gib).is_ok());
    for (text, needle) in [
        (
            "hidden = 16384\nlayers = 64\n",
            "training a policy of 64 hidden layers of 16384 needs at least 252.0 GiB",
        ),
        ("batch_size = 1000000\n", "`batch_size` is 1000000"),
        ("hidden = 10000000\n", "`hidden` is 10000000; at most 16384"),
    ] {
        let p = dir.join("policy.toml");
        std::fs::write(&p, text).unwrap();
        let err = crate::policy::train::PolicyTrainConfig::from_toml_file(&p)
            .unwrap_err()
            .to_string();
        assert!(err.contains("policy.toml") && err.contains(needle), "{err}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// An `s × s` dataset with every channel of the simple case: a band of road and one moving
/// vehicle, two training and one validation episode.
fn moving_vehicle_dataset(s: usize) -> WorldDataset {
    use crate::world::data::{FrameSpec, WorldEpisode};
    let names = Case::Simple.channels();
    let n = 12usize;
    let episode = |x0: usize| {
        let mut packed = Vec::new();
        for t in 0..n {
            let mut dense = vec![0u8; names.len() * s * s];
            for i in 0..s {
                for j in 0..s {
                    let road = (5..11).contains(&i);
                    dense[i * s + j] = u8::from(road);
                    dense[5 * s * s + i * s + j] = u8::from(!road);
                    let car = (6..9).contains(&i) && (x0 + t / 2..x0 + t / 2 + 3).contains(&j);
                    dense[2 * s * s + i * s + j] = u8::from(car);
                }
            }
            packed.extend(crate::world::data::pack_dense(&dense, names.len(), s, s));
        }
        WorldEpisode::from_packed(
            [n, names.len(), s, s],
            packed,
            ndarray::Array2::zeros((n, 4)),
            ndarray::Array2::zeros((n, 2)),
            vec![0; n],
            vec![false; n],
            ndarray::Array2::zeros((n, 8)),
        )
        .unwrap()
    };
    let frame = FrameSpec {
        height: s,
        width: s,
        meters_per_pixel: 2.4,
        channels: names.clone(),
        rate_hz: 20.0,
    };
    WorldDataset::in_memory(
        frame,
        vec![
            (episode(0), Split::Train),
            (episode(3), Split::Train),
            (episode(6), Split::Val),
        ],
    )
    .unwrap()
}

/// A bad configuration is refused with the file's name; a run resumes only with its own
/// configuration, and an interrupted run resumed gives the same model as an uninterrupted one.
#[test]
fn configs_are_checked_and_resume_is_exact() {
    let dir = tmpdir("resume");
    let toml_path = dir.join("bad.toml");
    std::fs::write(&toml_path, "context = 0\n").unwrap();
    let err = WorldTrainConfig::from_toml_file(&toml_path)
        .unwrap_err()
        .to_string();
    assert!(err.contains("bad.toml") && err.contains("context"), "{err}");
    std::fs::write(&toml_path, "contxt = 3\n").unwrap();
    let err = WorldTrainConfig::from_toml_file(&toml_path)
        .unwrap_err()
        .to_string();
    assert!(err.contains("bad.toml") && err.contains("contxt"), "{err}");

    let s = 16;
    let ds = moving_vehicle_dataset(s);
    let config = WorldTrainConfig {
        context: 2,
        horizon: 2,
        width: 4,
        latent: 2,
        batch_size: 2,
        steps: 4,
        val_every: 2,
        val_windows: 2,
        ..WorldTrainConfig::default()
    };
    let device = Device::flex().autodiff();
    let whole = dir.join("whole");
    // `--resume` where a run was killed before its first checkpoint starts it afresh.
    std::fs::create_dir_all(&whole).unwrap();
    train_world(&ds, &dir, &whole, &config, true, &device, &mut |_| {}).unwrap();
    let half = dir.join("half");
    let first = WorldTrainConfig {
        steps: 2,
        ..config.clone()
    };
    train_world(&ds, &dir, &half, &first, false, &device, &mut |_| {}).unwrap();
    // Without --resume an existing run is not overwritten.
    let err = train_world(&ds, &dir, &half, &config, false, &device, &mut |_| {})
        .unwrap_err()
        .to_string();
    assert!(err.contains("--resume"), "{err}");
    // Another configuration does not resume.
    let other = WorldTrainConfig {
        learning_rate: 0.01,
        ..config.clone()
    };
    let err = train_world(&ds, &dir, &half, &other, true, &device, &mut |_| {})
        .unwrap_err()
        .to_string();
    assert!(err.contains("different configuration"), "{err}");
    train_world(&ds, &dir, &half, &config, true, &device, &mut |_| {}).unwrap();
    crate::fingerprint::assert_same_run("world", &whole, &half);
    // Same losses logged, and the same weights: the same prediction, bit for bit
    // (safetensors bytes themselves are not compared: the header's order varies).
    let state =
        |d: &Path| -> State { read_json(&d.join("checkpoint").join("state.json")).unwrap() };
    let (a, b) = (state(&whole), state(&half));
    assert_eq!(
        serde_json::to_string(&a.history).unwrap(),
        serde_json::to_string(&b.history).unwrap()
    );
    let plain = Device::flex();
    let predict = |d: &Path, file: &str| -> Vec<f32> {
        let mcfg = model_config(&config, &ds);
        let mut m = WorldModel::new(&mcfg, &plain, 99).unwrap();
        let path = d.join("checkpoint").join(file);
        load_safetensors_into(&mut m, std::fs::read(&path).unwrap(), &path).unwrap();
        let x = Tensor::<4>::ones([1, 6, s, s], &plain).mul_scalar(0.5);
        let ctx = m.context(&[x.clone(), x.clone()]);
        let eps = Tensor::<4>::zeros([1, 2, 1, 1], &plain);
        m.step(&ctx, None, eps)
            .logits
            .to_data()
            .try_to_vec::<f32>()
            .unwrap()
    };
    assert_eq!(
        predict(&whole, &a.files.model_file),
        predict(&half, &b.files.model_file)
    );

    // The evaluation on the model's windows: the persistence baseline is exact on the static
    // classes and not on the moving vehicle; the model's own rollout is scored on the same
    // windows.
    use crate::world::eval::{Predictor, Threshold, eval_world};
    let report = |predictor| {
        let t = Threshold::Half;
        eval_world(&ds, &dir, &whole, predictor, t, Split::Val, 2, 100, &plain).unwrap()
    };
    let (model, last) = (report(Predictor::Model), report(Predictor::LastFrame));
    let iou = |r: &crate::world::eval::WorldEvalReport, class: &str| {
        let all = r.groups.iter().find(|g| g.group == "all").unwrap();
        assert!(all.windows > 0);
        all.classes.iter().find(|(n, _)| n == class).unwrap().1.iou
    };
    assert_eq!(iou(&last, "road"), 1.0);
    assert_eq!(iou(&last, "offroad"), 1.0);
    let vehicles = iou(&last, "vehicles");
    assert!(vehicles > 0.3 && vehicles < 1.0, "vehicles {vehicles}");
    assert_eq!(model.predictor, Predictor::Model);
    assert!((0.0..=1.0).contains(&iou(&model, "vehicles")));
    let cv = report(Predictor::ConstantVelocity);
    assert_eq!(iou(&cv, "road"), 1.0);
    assert!((0.0..=1.0).contains(&iou(&cv, "vehicles")));

    // `init` copies a trained model's weights; another architecture is refused, naming the
    // file. An anchored run (its lag clamped to the context) trains from an anchored init.
    let output = |m: &WorldModel| {
        let x = Tensor::<4>::ones([1, 6, s, s], &plain).mul_scalar(0.5);
        let eps = Tensor::<4>::zeros([1, 2, 1, 1], &plain);
        let out = m.step(&m.context(&[x.clone(), x]), None, eps).logits;
        out.to_data().try_to_vec::<f32>().unwrap()
    };
    let mcfg = model_config(&config, &ds);
    let mut fresh = WorldModel::new(&mcfg, &plain, 7).unwrap();
    init_from(&mut fresh, &mcfg, &whole, &plain).unwrap();
    let (_, trained) = WorldModelFile::load(&whole, &plain).unwrap();
    assert_eq!(output(&fresh), output(&trained));
    let anchored = WorldTrainConfig {
        persistence_logit: 3.0,
        transport: 3,
        velocity_anchor: true,
        ..config.clone()
    };
    let acfg = model_config(&anchored, &ds);
    assert_eq!(acfg.velocity_anchor.map(|cv| cv.lag), Some(1));
    let mut other = WorldModel::new(&acfg, &plain, 7).unwrap();
    let err = init_from(&mut other, &acfg, &whole, &plain)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("world.json") && err.contains("architecture"),
        "{err}"
    );
    let base = dir.join("anchored");
    train_world(&ds, &dir, &base, &anchored, false, &device, &mut |_| {}).unwrap();
    let warm = WorldTrainConfig {
        init: Some(base.clone()),
        steps: 2,
        ..anchored.clone()
    };
    let report = train_world(
        &ds,
        &dir,
        &dir.join("warm"),
        &warm,
        false,
        &device,
        &mut |_| {},
    )
    .unwrap();
    assert!(report.history.iter().all(|h| h.val.is_finite()));
    std::fs::write(&toml_path, "velocity_anchor = true\n").unwrap();
    let err = WorldTrainConfig::from_toml_file(&toml_path)
        .unwrap_err()
        .to_string();
    assert!(err.contains("velocity_anchor"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

/// A handful of frames is learned to IoU ≥ 0.95 on every class, by the prior's rollout (no
/// peeking at the future), and the loss, its KL part and the gradients stay finite.
#[test]
fn overfits_a_handful_of_frames() {
    let device = Device::flex().autodiff();
    let (s, n, t) = (16usize, 2usize, 2usize);
    let cfg = WorldModelConfig {
        channels: vec!["road".into(), "vehicles".into(), "offroad".into()],
        size: s,
        meters_per_pixel: 2.4,
        context: n,
        width: 8,
        latent: 2,
        persistence_logit: 0.0,
        transport: 0,
        motion_lag: 0,
        velocity_anchor: None,
    };
    let mut model = WorldModel::new(&cfg, &device, 3).unwrap();
    let mut optim: ModuleOptimizer = AdamConfig::new().init();
    let starts = [1usize, 4, 7];
    let seqs: Vec<_> = starts.iter().map(|&x| scene(x, n + t, s)).collect();
    let frames: Vec<Tensor<4>> = (0..n + t)
        .map(|k| {
            let data: Vec<f32> = seqs.iter().flat_map(|q| q[k].clone()).collect();
            Tensor::from_data(TensorData::new(data, [starts.len(), 3, s, s]), &device)
        })
        .collect();
    let mut rng = rng_for(7, 0, 0);
    let mut last = f64::NAN;
    for _ in 0..400 {
        let weights = LossWeights {
            beta: 1e-4,
            pos_weight: vec![1.0, 4.0, 1.0],
            iou: 0.5,
            coverage: Some((0, 2)),
        };
        let (loss, kl) = unrolled_loss(&model, &frames, n, &weights, &mut rng);
        last = f64::from(loss.clone().into_scalar::<f32>());
        assert!(last.is_finite() && kl.is_finite(), "loss {last}, kl {kl}");
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optim.step(3e-3, model, grads);
    }
    assert!(last < 0.05, "final loss {last}");
    let preds = rollout(&model, &frames[..n], t, 1);
    for (k, (p, truth)) in preds.iter().zip(&frames[n..]).enumerate() {
        let p = p.to_data().try_to_vec::<f32>().unwrap();
        let q = truth.to_data().try_to_vec::<f32>().unwrap();
        for c in 0..3 {
            let (mut inter, mut union) = (0usize, 0usize);
            for b in 0..starts.len() {
                let base = (b * 3 + c) * s * s;
                for (&x, &y) in p[base..base + s * s].iter().zip(&q[base..base + s * s]) {
                    inter += usize::from(x > 0.5 && y > 0.5);
                    union += usize::from(x > 0.5 || y > 0.5);
                }
            }
            let iou = inter as f64 / union.max(1) as f64;
            assert!(iou >= 0.95, "step {k} class {c}: IoU {iou}");
        }
    }
}
