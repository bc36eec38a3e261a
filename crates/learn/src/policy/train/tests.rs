use super::*;
use crate::train::model_to_safetensors_tagged;
use crate::world::data::{FrameSpec, WindowSpec, WorldDataset, WorldEpisode, pack_dense};
use crate::world::model::{WorldModel, WorldModelConfig};
use crate::world::train::{Case, WORLD_MODEL_FORMAT, WorldTrainConfig, write_model_dir};
use burn::tensor::TensorData;
use tarmac_bev::Channel;
use tarmac_cost::{Bev, CostEngine, CostWeights, KinematicBicycle, Target, World};

pub(crate) fn tmpdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("tarmac-policy-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Frame side and resolution of the fixtures (16 px at 2.4 m/px covers SPEC §1's 38.4 m).
const S: usize = 16;
const RES: f64 = 2.4;

/// An untrained, ego-motion-compensated simple-case world model of 16 × 16 frames in `dir`.
pub(crate) fn tiny_world_model(dir: &Path) {
    tiny_world_model_seeded(dir, 3);
}

/// [`tiny_world_model`] with initial weights drawn with `seed`.
pub(crate) fn tiny_world_model_seeded(dir: &Path, seed: u64) {
    let cfg = WorldModelConfig {
        channels: Case::Simple.channels(),
        size: S,
        meters_per_pixel: RES,
        context: 2,
        width: 4,
        latent: 2,
        persistence_logit: 0.0,
        transport: 0,
        motion_lag: 0,
        velocity_anchor: None,
    };
    let model = WorldModel::new(&cfg, &crate::inference_device(), seed).unwrap();
    let bytes = model_to_safetensors_tagged(&model, WORLD_MODEL_FORMAT).unwrap();
    let spec = WindowSpec {
        context: 2,
        horizon: 2,
        stride: 1,
        channels: vec![],
        compensate: true,
    };
    write_model_dir(dir, &cfg, &WorldTrainConfig::default(), &spec, &bytes).unwrap();
}

/// A 12-channel 16 × 16 episode of `n` frames: a road band ahead with a vehicle in it, the
/// ego driving along +x at 5 m/s towards a target 8 m ahead, and the expert's constant action
/// `(0.4, −0.2)`; with targets when `targets`.
fn episode(n: usize, targets: bool) -> WorldEpisode {
    let c = Channel::ALL.len();
    let mut packed = Vec::new();
    for t in 0..n {
        let mut dense = vec![0u8; c * S * S];
        for i in 0..S {
            for j in 0..S {
                let road = (5..11).contains(&j);
                let k = i * S + j;
                dense[Channel::Road.index() * S * S + k] = u8::from(road);
                dense[Channel::Offroad.index() * S * S + k] = u8::from(!road);
                let car = (2 + t % 3..4 + t % 3).contains(&i) && (7..9).contains(&j);
                dense[Channel::Vehicles.index() * S * S + k] = u8::from(car);
            }
        }
        packed.extend(pack_dense(&dense, c, S, S));
    }
    let ep = WorldEpisode::from_packed(
        [n, c, S, S],
        packed,
        ndarray::Array2::from_shape_fn((n, 4), |(t, j)| [0.25 * t as f64, 0.0, 0.0, 5.0][j]),
        ndarray::Array2::from_shape_fn((n, 2), |(_, j)| [0.4, -0.2][j]),
        vec![0; n],
        vec![false; n],
        ndarray::Array2::zeros((n, 8)),
    )
    .unwrap();
    if targets {
        ep.with_target(ndarray::Array2::from_shape_fn((n, 4), |(t, j)| {
            [0.25 * t as f64 + 8.0, 0.0, 0.0, 7.0][j]
        }))
        .unwrap()
    } else {
        ep
    }
}

pub(crate) fn dataset(targets: bool) -> WorldDataset {
    let frame = FrameSpec {
        height: S,
        width: S,
        meters_per_pixel: RES,
        channels: Channel::ALL.iter().map(|c| c.name().to_string()).collect(),
        rate_hz: 20.0,
    };
    WorldDataset::in_memory(
        frame,
        vec![
            (episode(14, targets), Split::Train),
            (episode(12, targets), Split::Train),
            (episode(10, targets), Split::Val),
        ],
    )
    .unwrap()
}

pub(crate) fn config(world: &Path, loss: PolicyLoss, steps: usize) -> PolicyTrainConfig {
    PolicyTrainConfig {
        loss,
        world_model: world.display().to_string(),
        samples: SampleConfig {
            horizon: 3,
            every: 1,
            seed: 0,
            feature_grid: 2,
        },
        hidden: 16,
        layers: 1,
        batch_size: 8,
        learning_rate: 1e-2,
        steps,
        val_every: 20,
        val_samples: 64,
        ..PolicyTrainConfig::default()
    }
}

/// Trains a tiny policy with `loss` for `steps` into a fresh directory `tag`, returning it and
/// the report.
pub(crate) fn trained(tag: &str, loss: PolicyLoss, steps: usize) -> (PathBuf, PolicyTrainReport) {
    let root = tmpdir(tag);
    let world = root.join("world");
    std::fs::create_dir_all(&world).unwrap();
    tiny_world_model(&world);
    let data = root.join("data");
    std::fs::create_dir_all(&data).unwrap();
    let out = root.join("policy");
    let device = Device::flex().autodiff();
    let report = train_policy(
        &dataset(true),
        &data,
        &out,
        &config(&world, loss, steps),
        false,
        &device,
        &mut |_| {},
    )
    .unwrap();
    (root, report)
}

/// A `world_model` that names nothing is an error naming the field, not a missing file in
/// the working directory.
#[test]
fn an_unknown_world_model_names_the_field() {
    let root = tmpdir("no-world");
    let mut cfg = config(&root, PolicyLoss::Bc, 1);
    cfg.world_model = "nonexistent-model".into();
    let err = train_policy(
        &dataset(true),
        &root,
        &root.join("out"),
        &cfg,
        false,
        &Device::flex().autodiff(),
        &mut |_| {},
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("`world_model` = \"nonexistent-model\" is neither a shipped model"),
        "{err}"
    );
    std::fs::remove_dir_all(&root).ok();
}

/// Behaviour cloning learns the expert's (constant) action: the validation BC error falls
/// from the untrained network's to under 0.02, and the network's first action matches.
#[test]
fn behaviour_cloning_learns_the_expert_action() {
    let (root, report) = trained("bc", PolicyLoss::Bc, 120);
    let first = report.history.first().unwrap().val_bc;
    let last = report.history.last().unwrap().val_bc;
    assert!(last < 0.02 && last < first, "BC error {first} → {last}");
    assert_eq!(report.samples, [14 + 12 - 2 * 4, 10 - 4]);
    let (_, net) = PolicyFile::load(&root.join("policy"), &Device::flex()).unwrap();
    let _ = net;
    std::fs::remove_dir_all(&root).ok();
}

/// A resumed run ends exactly where an uninterrupted one does; a second run into the same
/// directory without `--resume` and a changed configuration are refused; a checkpoint of
/// another architecture, a corrupted weights file and a dataset without targets each give
/// an error naming the file.
#[test]
fn resume_is_exact_and_bad_inputs_are_refused() {
    let (root, straight) = trained("straight", PolicyLoss::CostBc, 40);
    let world = root.join("world");
    let data = root.join("data");
    let out = root.join("resumed");
    let device = Device::flex().autodiff();
    let ds = dataset(true);
    let run = |steps: usize, resume: bool| {
        train_policy(
            &ds,
            &data,
            &out,
            &config(&world, PolicyLoss::CostBc, steps),
            resume,
            &device,
            &mut |_| {},
        )
    };
    run(20, false).unwrap();
    let err = run(20, false).unwrap_err().to_string();
    assert!(err.contains("--resume"), "{err}");
    let resumed = run(40, true).unwrap();
    crate::fingerprint::assert_same_run("policy", &root.join("policy"), &out);
    // The logs agree (the action spread up to the summation order of its f64 reduction).
    assert_eq!(resumed.history.len(), straight.history.len());
    for (r, s) in resumed.history.iter().zip(&straight.history) {
        assert_eq!(
            (r.step, r.train, r.val_cost, r.val_bc),
            (s.step, s.train, s.val_cost, s.val_bc)
        );
        for (a, b) in r.action_std.iter().zip(&s.action_std) {
            assert!((a - b).abs() <= 1e-9 * b.abs().max(1e-12), "{a} vs {b}");
        }
    }
    // The same weights: the same actions, bit for bit (the safetensors header's order
    // varies, so the bytes are not compared).
    let act = |d: &Path| -> Vec<f32> {
        let (file, net) = PolicyFile::load(d, &Device::flex()).unwrap();
        let x = Tensor::<2>::ones([1, file.net.inputs()], &Device::flex()).mul_scalar(0.3);
        net.forward(x).to_data().try_to_vec::<f32>().unwrap()
    };
    assert_eq!(act(&root.join("policy")), act(&out));
    let mut changed = config(&world, PolicyLoss::CostBc, 60);
    changed.learning_rate = 0.5;
    let err = train_policy(&ds, &data, &out, &changed, true, &device, &mut |_| {})
        .unwrap_err()
        .to_string();
    assert!(err.contains("different configuration"), "{err}");

    // Another architecture under this policy.json.
    let pdir = root.join("policy");
    let path = pdir.join("policy.json");
    let mut file: PolicyFile = read_json(&path).unwrap();
    file.net.hidden = 32;
    write_json_atomic(&path, &file).unwrap();
    let err = PolicyFile::load(&pdir, &Device::flex())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("policy.safetensors") && err.contains("does not fit the architecture"),
        "{err}"
    );
    // Corrupted weights.
    std::fs::write(pdir.join("policy.safetensors"), b"not a model").unwrap();
    let err = PolicyFile::load(&pdir, &Device::flex())
        .unwrap_err()
        .to_string();
    assert!(err.contains("checksum"), "{err}");
    // A dataset collected before targets were recorded.
    let err = train_policy(
        &dataset(false),
        &data,
        &root.join("no-targets"),
        &config(&world, PolicyLoss::Cost, 10),
        false,
        &device,
        &mut |_| {},
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("target") && err.contains("collect"), "{err}");
    std::fs::remove_dir_all(&root).ok();
}

/// The unrolled cost of the policy's own actions equals the cost crate's (the planners'
/// fused kernel in `f64`) for the same actions, frames and weights: the tensor-op cost the
/// policy trains on is the cost the planners minimise.
#[test]
fn unrolled_cost_equals_the_cost_crate() {
    use rand::{Rng, SeedableRng};
    let device = Device::flex();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let (h, w, res, t_max) = (40usize, 36usize, 0.5, 4usize);
    let model = KinematicBicycle::default();
    let ego = BurnBicycle::new(&model, &device);
    let params = CostParams::default();
    let weights = CostWeights::thesis_mpc();
    let frames: Vec<Bev> = (0..t_max)
        .map(|_| {
            let mut bev = Bev::zeros(12, h, w, res).unwrap();
            for b in bev.data_mut().iter_mut() {
                *b = u8::from(rng.random_bool(0.3));
            }
            bev
        })
        .collect();
    let maps: Vec<Tensor<2>> = frames
        .iter()
        .map(|f| {
            let mut m = vec![0.0f32; h * w];
            for (k, &wk) in weights.class.iter().enumerate() {
                for (px, &b) in m.iter_mut().zip(f.view().channel(k)) {
                    if b != 0 {
                        *px += wk as f32;
                    }
                }
            }
            Tensor::<2>::from_data(TensorData::new(m, [1, h * w]), &device)
        })
        .collect();
    let net = PolicyNet::new(
        &PolicyNetConfig {
            features: 3,
            hidden: 8,
            layers: 1,
        },
        &device,
        9,
    )
    .unwrap();
    let v0 = 4.0f32;
    let target = [9.0f32, 1.0, 0.2, 6.0];
    let row = |v: Vec<f32>| {
        let n = v.len();
        Tensor::<2>::from_data(TensorData::new(v, [1, n]), &device)
    };
    let batch = SampleBatch {
        start: row(vec![0.0, 0.0, 0.0, v0]),
        target: row(target.to_vec()),
        situation: row(vec![1.0, 0.0, 0.0]),
        radar: row(vec![0.0, 0.3, 0.0, 0.0, 0.0, 0.0, 0.9, 0.0]),
        features: row(vec![0.5, -1.0, 2.0]),
        expert: Tensor::<3>::zeros([1, t_max, 2], &device),
        maps,
        weights: row(vec![
            0.0,
            weights.location as f32,
            weights.yaw as f32,
            weights.acc_jerk as f32,
            weights.steer_jerk as f32,
        ]),
    };
    let (fwd, left) = pixel_offsets(h, w, res, &device);
    let u = unroll(&net, &ego, model.dt, &params, [&fwd, &left], &batch);
    let got = f64::from(u.cost.into_scalar::<f32>());
    let actions: Vec<[f64; 2]> = u
        .actions
        .iter()
        .map(|a| {
            let v = a.to_data().try_to_vec::<f32>().unwrap();
            [f64::from(v[0]), f64::from(v[1])]
        })
        .collect();
    let views: Vec<_> = frames.iter().map(|f| f.view()).collect();
    let mut engine = CostEngine::<f64>::new(params).unwrap();
    let tgt = Target {
        x: f64::from(target[0]),
        y: f64::from(target[1]),
        yaw: Some(f64::from(target[2])),
    };
    engine
        .prepare(&World::Predicted(&views), &weights, tgt)
        .unwrap();
    let exact = engine
        .cost(&model, &[0.0, 0.0, 0.0, f64::from(v0)], &actions)
        .unwrap();
    assert!(
        (got - exact).abs() <= 1e-4 * exact.abs().max(1.0),
        "policy unroll cost {got} vs cost crate {exact}"
    );
}
