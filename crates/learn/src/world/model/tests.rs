use super::*;
use burn::tensor::TensorData;

fn config(n: usize) -> WorldModelConfig {
    WorldModelConfig {
        channels: vec!["road".into(), "vehicles".into(), "offroad".into()],
        size: 16,
        meters_per_pixel: 2.4,
        context: n,
        width: 4,
        latent: 2,
        persistence_logit: 0.0,
        transport: 0,
        motion_lag: 0,
        velocity_anchor: None,
    }
}

/// With a velocity anchor a fresh transport model starts from the newest frame with its
/// vehicles moved on at their tracked velocity, step after step of an unroll (the tracks come
/// from the real context, whatever is pushed); the anchor needs its prerequisites.
#[test]
fn velocity_anchor_starts_from_the_extrapolated_frame() {
    let device = Device::flex();
    let s = 16;
    // One sample, three frames: road on the left half, a 2 × 3 car driving right 1 px/frame.
    let frame = |col: usize| {
        let mut v = vec![0.0f32; 3 * s * s];
        for y in 0..s {
            for x in 0..s / 2 {
                v[y * s + x] = 1.0;
            }
        }
        for y in 6..8 {
            for x in col..col + 3 {
                v[(s + y) * s + x] = 1.0;
            }
        }
        Tensor::<4>::from_data(TensorData::new(v, [1, 3, s, s]), &device)
    };
    let frames = vec![frame(2), frame(3), frame(4)];
    let cfg = WorldModelConfig {
        persistence_logit: 3.0,
        transport: 3,
        velocity_anchor: Some(ConstantVelocity {
            lag: 2,
            every: 1,
            reach: 1.5,
        }),
        ..config(3)
    };
    let m = WorldModel::new(&cfg, &device, 2).unwrap();
    let mut ctx = m.context(&frames);
    for step in 1..=3 {
        let eps = Tensor::<4>::zeros([1, 2, 1, 1], &device);
        let logits = m.step(&ctx, None, eps).logits;
        let want = frame(4 + step).to_data().try_to_vec::<f32>().unwrap();
        let got = logits.clone().to_data().try_to_vec::<f32>().unwrap();
        for (i, (l, on)) in got.iter().zip(&want).enumerate() {
            assert_eq!(*l > 0.0, *on > 0.5, "step {step}, pixel {i}: logit {l}");
        }
        // What is pushed does not change the tracks: here the newest frame again.
        m.push(&mut ctx, frames[2].clone());
    }
    for (bad, what) in [
        (
            WorldModelConfig {
                persistence_logit: 0.0,
                transport: 0,
                ..cfg.clone()
            },
            "persistence_logit",
        ),
        (
            WorldModelConfig {
                channels: vec!["road".into(), "offroad".into(), "lane_markings".into()],
                ..cfg.clone()
            },
            "vehicles",
        ),
        (
            WorldModelConfig {
                velocity_anchor: Some(ConstantVelocity {
                    lag: 3,
                    every: 1,
                    reach: 1.5,
                }),
                ..cfg.clone()
            },
            "lag",
        ),
    ] {
        assert!(bad.validate().unwrap_err().contains(what), "{what}");
    }
}

#[test]
fn shapes_of_one_unrolled_step() {
    let device = Device::flex();
    let cfg = config(3);
    let m = WorldModel::new(&cfg, &device, 0).unwrap();
    let frames: Vec<_> = (0..3)
        .map(|k| {
            let v: Vec<f32> = (0..2 * 3 * 16 * 16)
                .map(|i| ((i * 7 + k) % 5) as f32 / 4.0)
                .collect();
            Tensor::<4>::from_data(TensorData::new(v, [2, 3, 16, 16]), &device)
        })
        .collect();
    let mut ctx = m.context(&frames);
    let eps = Tensor::<4>::zeros([2, 2, 1, 1], &device);
    let out = m.step(&ctx, Some(frames[0].clone()), eps.clone());
    assert_eq!(out.logits.dims(), [2, 3, 16, 16]);
    assert_eq!(out.prior.mean.dims(), [2, 2, 1, 1]);
    assert_eq!(out.posterior.as_ref().unwrap().kl(&out.prior).dims(), [2]);
    m.push(&mut ctx, probabilities(out.logits));
    assert_eq!(ctx.len(), 3);
    assert_eq!(m.past_features(&ctx, 1).dims(), [2, 16]);
    assert_eq!(m.past_features(&ctx, 2).dims(), [2, 64]);
    // The one-pass features are the windowed ones.
    let window: Vec<Tensor<4>> = frames[1..]
        .iter()
        .cloned()
        .chain([probabilities(
            m.step(&m.context(&frames), None, eps.clone()).logits,
        )])
        .collect();
    let a = m
        .past_features(&m.context(&window), 2)
        .to_data()
        .try_to_vec::<f32>()
        .unwrap();
    let b = m
        .past_features_of(&window, 2)
        .to_data()
        .try_to_vec::<f32>()
        .unwrap();
    for (x, y) in a.iter().zip(&b) {
        assert!((x - y).abs() <= 1e-6 * x.abs().max(1.0), "{x} vs {y}");
    }
    assert!(m.step(&ctx, None, eps).posterior.is_none());
}

/// Three 0/1 context frames `[2, 3, 16, 16]`, oldest first.
fn binary_frames(device: &Device) -> Vec<Tensor<4>> {
    (0..3)
        .map(|k| {
            let v: Vec<f32> = (0..2 * 3 * 16 * 16)
                .map(|i| f32::from(u8::from((i * 7 + k) % 5 < 2)))
                .collect();
            Tensor::<4>::from_data(TensorData::new(v, [2, 3, 16, 16]), device)
        })
        .collect()
}

/// With a persistence offset the decoder's logits move by exactly `±k` with the newest frame,
/// so a large `k` makes a fresh model repeat the newest frame; the offset adds no weights (one
/// seed gives the same weights with and without it).
#[test]
fn persistence_offset_starts_from_the_newest_frame() {
    let device = Device::flex();
    let frames = binary_frames(&device);
    let eps = Tensor::<4>::zeros([2, 2, 1, 1], &device);
    let logits = |k: f64| -> Vec<f32> {
        let cfg = WorldModelConfig {
            persistence_logit: k,
            ..config(3)
        };
        let m = WorldModel::new(&cfg, &device, 5).unwrap();
        m.step(&m.context(&frames), None, eps.clone())
            .logits
            .to_data()
            .try_to_vec::<f32>()
            .unwrap()
    };
    let newest = frames[2].to_data().try_to_vec::<f32>().unwrap();
    let (plain, offset) = (logits(0.0), logits(30.0));
    for ((a, b), on) in plain.iter().zip(&offset).zip(&newest) {
        let want = a + if *on > 0.5 { 30.0 } else { -30.0 };
        assert!((b - want).abs() < 1e-4, "{b} vs {want}");
        assert_eq!(*b > 0.0, *on > 0.5);
    }
    let bad = WorldModelConfig {
        persistence_logit: -1.0,
        ..config(3)
    };
    assert!(bad.validate().unwrap_err().contains("persistence_logit"));
}

/// The transport moves a channel by exactly one pixel when its weights pick one offset, keeps
/// it where the centre wins (a fresh head), repeats the edge beyond the border, and a fresh
/// transport model starts from persistence; bad sides are refused.
#[test]
fn transport_moves_pixels_and_starts_in_place() {
    let device = Device::flex();
    let (s, c) = (6usize, 2usize);
    let v: Vec<f32> = (0..c * s * s).map(|i| (i % 7) as f32 / 6.0).collect();
    let frame = Tensor::<4>::from_data(TensorData::new(v.clone(), [1, c, s, s]), &device);
    // Channel 0 takes offset 5 (dy = 1, dx = 2: the pixel to the right, one row down —
    // offsets are row-major over dy, dx ∈ {0, 1, 2}, centre 4), channel 1 keeps the centre.
    let mut logits = vec![0.0f32; 9 * c * s * s];
    for k in 0..9 {
        for ch in 0..c {
            let want = if ch == 0 { 5 } else { 4 };
            let value = if k == want { 60.0 } else { -60.0 };
            for px in 0..s * s {
                logits[(k * c + ch) * s * s + px] = value;
            }
        }
    }
    let logits = Tensor::<4>::from_data(TensorData::new(logits, [1, 9 * c, s, s]), &device);
    let out = transport(frame.clone(), logits, 3)
        .to_data()
        .try_to_vec::<f32>()
        .unwrap();
    for y in 0..s {
        for x in 0..s {
            let src = |ch: usize, yy: usize, xx: usize| v[(ch * s + yy) * s + xx];
            let moved = src(0, y, (x + 1).min(s - 1));
            assert!((out[y * s + x] - moved).abs() < 1e-5, "({y}, {x})");
            assert!((out[(s + y) * s + x] - src(1, y, x)).abs() < 1e-5);
        }
    }
    // A fresh transport model starts at persistence: zero residual logits and transport
    // weights near their centre bias, so each logit is the offset of a mix of the newest
    // frame that keeps most of each pixel.
    let cfg = WorldModelConfig {
        persistence_logit: 3.0,
        transport: 3,
        ..config(3)
    };
    let m = WorldModel::new(&cfg, &device, 2).unwrap();
    let frames = binary_frames(&device);
    let eps = Tensor::<4>::zeros([2, 2, 1, 1], &device);
    let logits = m
        .step(&m.context(&frames), None, eps)
        .logits
        .to_data()
        .try_to_vec::<f32>()
        .unwrap();
    let newest = frames[2].to_data().try_to_vec::<f32>().unwrap();
    for (i, (l, on)) in logits.iter().zip(&newest).enumerate() {
        // At least 90 % of each pixel stays in place: |logit| ≥ 3·(2·0.9 − 1), on its side.
        assert!(l.abs() >= 2.4, "pixel {i}: logit {l}");
        assert_eq!(*l > 0.0, *on > 0.5, "pixel {i}");
    }
    // The motion input widens the transport head only; a step runs on the same context.
    let moving = WorldModelConfig {
        motion_lag: 2,
        ..cfg.clone()
    };
    let mm = WorldModel::new(&moving, &device, 2).unwrap();
    let eps = Tensor::<4>::zeros([2, 2, 1, 1], &device);
    let out = mm.step(&mm.context(&frames), None, eps);
    assert_eq!(out.logits.dims(), [2, 3, 16, 16]);
    for lag in [3, 4] {
        let bad = WorldModelConfig {
            motion_lag: lag,
            ..cfg.clone()
        };
        assert!(bad.validate().unwrap_err().contains("motion_lag"));
    }
    let no_transport = WorldModelConfig {
        motion_lag: 1,
        ..config(3)
    };
    assert!(no_transport.validate().unwrap_err().contains("motion_lag"));
    for bad in [(2, 3.0), (9, 3.0), (3, 0.0)] {
        let cfg = WorldModelConfig {
            transport: bad.0,
            persistence_logit: bad.1,
            ..config(3)
        };
        assert!(cfg.validate().unwrap_err().contains("transport"));
    }
}

#[test]
fn kl_of_gaussians_by_hand() {
    let device = Device::flex();
    let g = |m: f32, lv: f32| Gaussian {
        mean: Tensor::<4>::from_data(TensorData::new(vec![m], [1, 1, 1, 1]), &device),
        log_var: Tensor::<4>::from_data(TensorData::new(vec![lv], [1, 1, 1, 1]), &device),
    };
    // KL(N(1, e^0) ‖ N(0, e^1)) = ½(1 + (1 + 1)/e − 1).
    let kl: f32 = g(1.0, 0.0).kl(&g(0.0, 1.0)).into_scalar();
    let want = 0.5 * (1.0 + 2.0 / std::f32::consts::E - 1.0);
    assert!((kl - want).abs() < 1e-5, "{kl} vs {want}");
    let zero: f32 = g(0.3, -0.2).kl(&g(0.3, -0.2)).into_scalar();
    assert!(zero.abs() < 1e-6);
}

/// The soft IoU is the IoU on 0/1 outputs, by hand on soft ones, and 1 on empty channels.
#[test]
fn soft_iou_by_hand() {
    let device = Device::flex();
    let t = |v: Vec<f32>| Tensor::<4>::from_data(TensorData::new(v, [1, 2, 2, 2]), &device);
    let target = t(vec![1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    let hard = t(vec![1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    let soft = t(vec![0.5, 1.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0]);
    let iou = |p| {
        soft_iou_per_channel(p, target.clone(), None)
            .to_data()
            .try_to_vec::<f32>()
            .unwrap()
    };
    let (a, b) = (iou(hard.clone()), iou(soft));
    assert!(
        (a[0] - 1.001 / 3.001).abs() < 1e-6 && (a[1] - 1.0).abs() < 1e-6,
        "{a:?}"
    );
    // Σ p·t = 1.5; Σ (p + t − p·t) = 2.0 + 2.0 − 1.5 = 2.5.
    assert!((b[0] - 1.501 / 2.501).abs() < 1e-6, "{b:?}");
    // A mask leaving out the false alarm's pixel leaves one hit and one miss.
    let mask = Tensor::<4>::from_data(
        TensorData::new(vec![1.0, 1.0, 0.0, 1.0], [1, 1, 2, 2]),
        &device,
    );
    let m = soft_iou_per_channel(hard, target.clone(), Some(&mask))
        .to_data()
        .try_to_vec::<f32>()
        .unwrap();
    assert!((m[0] - 1.001 / 2.001).abs() < 1e-6, "{m:?}");
}

#[test]
fn bce_matches_the_formula() {
    let device = Device::flex();
    let x = Tensor::<4>::from_data(TensorData::new(vec![2.0f32, -1.0], [1, 2, 1, 1]), &device);
    let y = Tensor::<4>::from_data(TensorData::new(vec![1.0f32, 1.0], [1, 2, 1, 1]), &device);
    let l = bce_per_channel(x, y, &[1.0, 3.0], None)
        .to_data()
        .try_to_vec::<f32>()
        .unwrap();
    let sp = |v: f32| (1.0 + (-v).exp()).ln();
    assert!((l[0] - sp(2.0)).abs() < 1e-5);
    assert!((l[1] - 3.0 * sp(-1.0)).abs() < 1e-5);
}
