use super::*;

fn tmpdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("tarmac-wdata-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A synthetic episode of `n` 2 × 4 × 4 frames: channel 0 of frame `t` has pixel `t % 16`
/// set, channel 1 is all set; the ego drives along +x at 1 m per frame; frames listed in
/// `turns` are turning.
fn episode(n: usize, turns: &[usize]) -> WorldEpisode {
    let (c, h, w) = (2, 4, 4);
    let mut frames = Vec::new();
    for t in 0..n {
        let mut dense = vec![0u8; c * h * w];
        dense[t % 16] = 1;
        dense[h * w..].fill(1);
        frames.extend(pack_dense(&dense, c, h, w));
    }
    WorldEpisode::from_packed(
        [n, c, h, w],
        frames,
        Array2::from_shape_fn((n, 4), |(t, j)| [t as f64, 0.0, 0.0, 20.0][j]),
        Array2::from_shape_fn((n, 2), |(t, j)| [0.5, -0.1 * (t % 3) as f64][j]),
        (0..n).map(|t| (t % 4) as u8).collect(),
        (0..n).map(|t| turns.contains(&t)).collect(),
        Array2::from_shape_fn((n, RADAR_BEAMS), |(t, j)| (t + j) as f32 * 0.5),
    )
    .unwrap()
}

fn spec44() -> FrameSpec {
    FrameSpec {
        height: 4,
        width: 4,
        meters_per_pixel: 1.0,
        channels: vec!["vehicles".into(), "road".into()],
        rate_hz: RATE_HZ,
    }
}

#[test]
fn npz_round_trip_and_numpy_bit_order() {
    let dir = tmpdir("rt");
    let ep = episode(12, &[3, 4]);
    let p = dir.join("e.npz");
    ep.write_npz(&p).unwrap();
    let back = WorldEpisode::read_npz(&p).unwrap();
    assert_eq!(back, ep);
    // numpy's packbits order: pixel 0 is bit 7 of byte 0, pixel 8 is bit 7 of byte 1,
    // pixel 10 bit 5 of byte 1.
    assert_eq!(back.packed_channel(0, 0), &[0x80, 0x00]);
    assert_eq!(back.packed_channel(8, 0), &[0x00, 0x80]);
    assert_eq!(back.packed_channel(10, 0), &[0x00, 0x20]);
    let mut out = vec![0.0; 16];
    back.unpack_channel(5, 0, &mut out);
    assert_eq!(out.iter().position(|&v| v == 1.0), Some(5));
    assert_eq!(out.iter().sum::<f32>(), 1.0);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn corrupted_truncated_and_wrong_shape_npz_are_clear_errors() {
    let dir = tmpdir("bad");
    let good = dir.join("good.npz");
    episode(40, &[]).write_npz(&good).unwrap();
    let bytes = std::fs::read(&good).unwrap();
    let trunc = dir.join("truncated.npz");
    std::fs::write(&trunc, &bytes[..bytes.len() / 2]).unwrap();
    let err = WorldEpisode::read_npz(&trunc).unwrap_err().to_string();
    assert!(err.contains("truncated.npz"), "{err}");
    let mut garbled = bytes.clone();
    for b in garbled.iter_mut().skip(60).take(2000) {
        *b ^= 0x5a;
    }
    let corrupt = dir.join("corrupt.npz");
    std::fs::write(&corrupt, &garbled).unwrap();
    let err = WorldEpisode::read_npz(&corrupt).unwrap_err().to_string();
    assert!(err.contains("corrupt.npz"), "{err}");

    // A well-formed archive whose `frames` does not match `shape`.
    let mut ep = episode(6, &[]);
    ep.shape[3] = 8; // claims 4×8 frames: 4 packed bytes per channel, the file has 2
    let wrong = dir.join("wrong_shape.npz");
    ep.write_npz(&wrong).unwrap();
    let err = WorldEpisode::read_npz(&wrong).unwrap_err();
    assert!(
        matches!(&err, LearnError::BadShape { array, .. } if array == "frames"),
        "{err}"
    );
    assert!(err.to_string().contains("wrong_shape.npz"), "{err}");

    // `ego` with a row too few.
    let mut ep = episode(6, &[]);
    ep.ego = Array2::zeros((5, 4));
    let short = dir.join("short_ego.npz");
    ep.write_npz(&short).unwrap();
    let err = WorldEpisode::read_npz(&short).unwrap_err().to_string();
    assert!(
        err.contains("short_ego.npz") && err.contains("`ego`"),
        "{err}"
    );

    // A bad light code.
    let mut ep = episode(6, &[]);
    ep.light[2] = 7;
    let light = dir.join("light.npz");
    ep.write_npz(&light).unwrap();
    let err = WorldEpisode::read_npz(&light).unwrap_err().to_string();
    assert!(err.contains("`light` at row 2"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

fn write_set(dir: &Path) -> WorldDataset {
    let eps = vec![
        (episode(20, &[10, 11, 12, 13, 14]), Split::Train),
        (episode(12, &[]), Split::Val),
    ];
    let ds = WorldDataset::in_memory(spec44(), eps).unwrap();
    for (e, ep) in ds.manifest.episodes.iter().zip(&ds.episodes) {
        ep.write_npz(&dir.join(&e.file)).unwrap();
    }
    ds.manifest.write(dir).unwrap();
    ds
}

#[test]
fn dataset_loads_and_bad_manifests_name_the_problem() {
    let dir = tmpdir("set");
    let ds = write_set(&dir);
    let back = WorldDataset::load(&dir).unwrap();
    assert_eq!(back.episodes, ds.episodes);
    assert_eq!(back.split(Split::Val), vec![1]);
    assert_eq!(back.channel_index("road"), Some(1));
    assert_eq!(back.channel_index("pedestrians"), None);
    assert_eq!(back.manifest.turning_frames, 5);

    let mpath = dir.join(MANIFEST_FILE);
    let text = std::fs::read_to_string(&mpath).unwrap();
    std::fs::write(&mpath, text.replace("\"frames\": 32,", "\"frames\": 33,")).unwrap();
    let err = WorldDataset::load(&dir).unwrap_err().to_string();
    assert!(
        err.contains("manifest.json") && err.contains("totals"),
        "{err}"
    );

    std::fs::write(&mpath, text.replace("\"height\": 4", "\"height\": 8")).unwrap();
    let err = WorldDataset::load(&dir).unwrap_err().to_string();
    assert!(
        err.contains("episode_0000.npz") && err.contains("2×8×4"),
        "{err}"
    );

    std::fs::write(&mpath, &text[..text.len() / 2]).unwrap();
    let err = WorldDataset::load(&dir).unwrap_err().to_string();
    assert!(
        err.contains("manifest.json") && err.contains("line"),
        "{err}"
    );

    // Another channel table is refused by name; a manifest from before the field reads as 1.
    let current = format!("\"channel_table\": {}", tarmac_geom::CHANNEL_TABLE_VERSION);
    assert!(text.contains(&current), "{text}");
    let other = tarmac_geom::CHANNEL_TABLE_VERSION + 1;
    std::fs::write(
        &mpath,
        text.replace(&current, &format!("\"channel_table\": {other}")),
    )
    .unwrap();
    let err = WorldDataset::load(&dir).unwrap_err().to_string();
    assert!(
        err.contains("manifest.json")
            && err.contains(&format!("channel table version {other}"))
            && err.contains("re-collect"),
        "{err}"
    );
    std::fs::write(&mpath, text.replace(&format!("{current},"), "")).unwrap();
    assert_eq!(
        WorldDataset::load(&dir)
            .map(|d| d.manifest.channel_table)
            .ok(),
        (tarmac_geom::CHANNEL_TABLE_VERSION == 1).then_some(1)
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn windows_count_and_turning_majority() {
    let dir = tmpdir("win");
    let ds = write_set(&dir);
    std::fs::remove_dir_all(&dir).unwrap();
    let spec = WindowSpec {
        context: 3,
        horizon: 4,
        stride: 1,
        channels: vec![0],
        compensate: false,
    };
    // Episode 0 has 20 frames and a 7-frame span: 14 windows; episode 1 is not in train.
    let w = world_windows(&ds, Split::Train, &spec);
    assert_eq!(w.len(), 14);
    assert!(w.iter().all(|w| w.episode == 0));
    // Future frames of the window at `start` are start+3 ..= start+6 and turns are 10..=14:
    // a majority (≥ 3 of 4) for starts 6 (9-12) to 9 (12-15), not for 5 (8-11) or 10.
    let turning: Vec<usize> = w.iter().filter(|w| w.turning).map(|w| w.start).collect();
    assert_eq!(turning, vec![6, 7, 8, 9]);
    assert_eq!(world_windows(&ds, Split::Val, &spec).len(), 12 - 7 + 1);
    let slow = WindowSpec { stride: 4, ..spec };
    // Span (7 − 1) · 4 + 1 = 25 > 20: no window; the 12-frame episode has none either.
    assert!(world_windows(&ds, Split::Train, &slow).is_empty());
    let slow = WindowSpec {
        context: 2,
        horizon: 2,
        stride: 4,
        channels: vec![0],
        compensate: false,
    };
    assert_eq!(world_windows(&ds, Split::Train, &slow).len(), 20 - 13 + 1);
}

#[test]
fn fill_window_selects_channels_and_strides() {
    let ds = WorldDataset::in_memory(spec44(), vec![(episode(30, &[]), Split::Train)]).unwrap();
    let spec = WindowSpec {
        context: 2,
        horizon: 3,
        stride: 4,
        channels: vec![1, 0],
        compensate: false,
    };
    let w = world_windows(&ds, Split::Train, &spec);
    let win = w[2]; // start 2: frames 2, 6, 10, 14, 18
    assert_eq!(win.start, 2);
    let mut out = vec![9.0; 5 * 2 * 16];
    fill_window(&ds, &win, &spec, &mut out);
    for (k, frame) in out.chunks_exact(32).enumerate() {
        let t = 2 + 4 * k;
        // Model channel 0 is dataset channel 1 (all ones), model channel 1 has pixel t % 16.
        assert!(frame[..16].iter().all(|&v| v == 1.0), "frame {k}");
        let set: Vec<usize> = (0..16).filter(|&p| frame[16 + p] == 1.0).collect();
        assert_eq!(set, vec![t % 16], "frame {k}");
    }
}

#[test]
fn fill_window_compensates_ego_motion() {
    // The ego moves 1 m (one pixel) forward per frame, so with compensation the all-ones
    // channel of frame t, seen from the last context frame, is shifted by the distance.
    let ds = WorldDataset::in_memory(spec44(), vec![(episode(10, &[]), Split::Train)]).unwrap();
    let spec = WindowSpec {
        context: 2,
        horizon: 2,
        stride: 1,
        channels: vec![1],
        compensate: true,
    };
    let mut out = vec![0.0; 4 * 16];
    let w = world_windows(&ds, Split::Train, &spec)[0];
    fill_window(&ds, &w, &spec, &mut out);
    let rows =
        |f: &[f32]| -> Vec<f32> { (0..4).map(|i| f[i * 4..i * 4 + 4].iter().sum()).collect() };
    // Frame 0 is 1 m behind "now" (frame 1): the top row of "now" (3.5 m ahead, 4.5 m
    // ahead of frame 0) is beyond what frame 0 covers.
    assert_eq!(rows(&out[..16]), vec![0.0, 4.0, 4.0, 4.0]);
    assert_eq!(rows(&out[16..32]), vec![4.0; 4]);
    // Frame 3 is 2 m ahead: the bottom two rows of "now" are behind it.
    assert_eq!(rows(&out[48..64]), vec![4.0, 4.0, 0.0, 0.0]);
}

#[test]
fn reproject_identity_shift_and_rotation() {
    let (h, w, res) = (8, 8, 1.0);
    let mut src = vec![0.0f32; 2 * h * w];
    src[6 * w] = 1.0; // channel 0, pixel (6, 0): 1.5 m ahead, 3.5 m left
    src[h * w + 3 * w + 5] = 1.0; // channel 1, pixel (3, 5)
    let pose = [10.0, -4.0, 0.7];
    let mut out = vec![0.0f32; src.len()];
    reproject(&src, pose, pose, h, w, res, &mut out);
    assert_eq!(out, src, "same pose, same frame");

    // Moving 2 m forward along the heading: a world point moves 2 rows down.
    let ahead = [
        pose[0] + 2.0 * pose[2].cos(),
        pose[1] + 2.0 * pose[2].sin(),
        pose[2],
    ];
    reproject(&src, pose, ahead, h, w, res, &mut out);
    assert_eq!(out[h * w + 5 * w + 5], 1.0);
    assert_eq!(out.iter().sum::<f32>(), 1.0, "pixel (6, 0) falls behind");

    // Turning 90° left in place: the point 1.5 m ahead / 3.5 m left becomes 3.5 m ahead /
    // 1.5 m right, i.e. pixel (4, 5); channel 1's (3, 5) (4.5 m ahead, 1.5 m right) ends
    // up 1.5 m behind: outside.
    let turned = [pose[0], pose[1], pose[2] + std::f64::consts::FRAC_PI_2];
    reproject(&src, pose, turned, h, w, res, &mut out);
    assert_eq!(out[4 * w + 5], 1.0);
    assert_eq!(out.iter().sum::<f32>(), 1.0);
}
