//! `tarmac bev`: bird's-eye-view frames of described scenes (SPEC §9, `crates/bev/SCENE.md`).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use tarmac_bev::{BevConfig, BevFrame, BevRenderer, Channel, MapLayers, Scene, legend};
use tarmac_map::RoadNetwork;

use crate::town::resolve_town;

/// BEV subcommands.
#[derive(Subcommand)]
pub enum BevCommand {
    /// Render one BEV frame of a scene JSON (town, ego, vehicles, pedestrians, lights, route).
    Render(RenderArgs),
}

/// Arguments of `tarmac bev render`.
#[derive(Args)]
pub struct RenderArgs {
    /// The scene JSON file (format: crates/bev/SCENE.md).
    #[arg(long)]
    scene: PathBuf,
    /// Output file: `.png` (colour legend of thesis Table 3.1) or `.npy` (uint8 0/1, [C, H, W]).
    #[arg(short, long)]
    output: PathBuf,
    /// Frame height and width in pixels; the resolution keeps the SPEC's 38.4 m coverage
    /// (96 → 0.4 m/px) unless --meters-per-pixel is given.
    #[arg(long, default_value_t = 192)]
    size: usize,
    /// Metres per pixel (default: 38.4 m / size).
    #[arg(long)]
    meters_per_pixel: Option<f64>,
    /// Channels to render, comma-separated names in frame order (default: all 12), e.g.
    /// `road,lane_markings,vehicles,green_lights,red_yellow_lights,offroad`.
    #[arg(long, value_delimiter = ',')]
    channels: Vec<String>,
    /// Enlarge the PNG this many times (pixel repetition).
    #[arg(long, default_value_t = 1)]
    scale: u32,
    /// Print a JSON summary on stdout.
    #[arg(long)]
    json: bool,
}

/// Runs a `tarmac bev` subcommand.
pub fn run(cmd: BevCommand) -> Result<()> {
    match cmd {
        BevCommand::Render(args) => render(&args),
    }
}

fn config_of(args: &RenderArgs) -> Result<BevConfig> {
    let mut config = BevConfig::full_at(args.size).context("--size")?;
    if let Some(m) = args.meters_per_pixel {
        config.meters_per_pixel = m;
    }
    if !args.channels.is_empty() {
        config.channels = args
            .channels
            .iter()
            .map(|name| {
                Channel::from_name(name.trim()).with_context(|| {
                    let names: Vec<&str> = Channel::ALL.iter().map(|c| c.name()).collect();
                    format!(
                        "--channels: unknown channel '{name}' (known: {})",
                        names.join(", ")
                    )
                })
            })
            .collect::<Result<_>>()?;
    }
    config.validate().context("BEV configuration")?;
    Ok(config)
}

fn render(args: &RenderArgs) -> Result<()> {
    #[derive(PartialEq)]
    enum Out {
        Png,
        Npy,
    }
    let out = match args.output.extension().and_then(|e| e.to_str()) {
        Some(e) if e.eq_ignore_ascii_case("png") => Out::Png,
        Some(e) if e.eq_ignore_ascii_case("npy") => Out::Npy,
        _ => bail!("{}: output must end in .png or .npy", args.output.display()),
    };
    let config = config_of(args)?;
    anyhow::ensure!(
        args.scale >= 1,
        "--scale must be at least 1, not {}",
        args.scale
    );
    let scale = u64::from(args.scale);
    legend::check_image_size(config.width as u64 * scale, config.height as u64 * scale)
        .with_context(|| format!("--scale {}", args.scale))?;
    let scene = Scene::from_file(&args.scene)?;
    let town =
        resolve_town(&scene.town).with_context(|| format!("{}: town", args.scene.display()))?;
    let net = RoadNetwork::from_file(&town)?;
    let layers = Arc::new(MapLayers::build(&net, config.meters_per_pixel)?);
    let mut renderer = BevRenderer::new(layers, config.clone())?;
    let mut frame = BevFrame::for_config(&config);
    renderer.render_scene(&net, &scene, &args.scene, &mut frame)?;
    match out {
        Out::Npy => frame.write_npy(&args.output)?,
        Out::Png => {
            let img = legend::to_rgb(&frame, &config.channels)?;
            legend::save_png(&legend::upscale(&img, args.scale), &args.output)?;
        }
    }
    report(args, &config, &frame, &town, renderer.route_lanes().len())
}

fn report(
    args: &RenderArgs,
    config: &BevConfig,
    frame: &BevFrame,
    town: &Path,
    route_lanes: usize,
) -> Result<()> {
    let counts: Vec<(&str, usize)> = config
        .channels
        .iter()
        .enumerate()
        .map(|(k, c)| (c.name(), frame.count(k)))
        .collect();
    if args.json {
        let pixels: serde_json::Map<String, serde_json::Value> = counts
            .iter()
            .map(|&(n, c)| (n.to_string(), c.into()))
            .collect();
        let v = serde_json::json!({
            "output": args.output.display().to_string(),
            "town": town.display().to_string(),
            "channels": config.channels.iter().map(|c| c.name()).collect::<Vec<_>>(),
            "height": config.height,
            "width": config.width,
            "meters_per_pixel": config.meters_per_pixel,
            "route_lanes": route_lanes,
            "pixels_set": pixels,
        });
        println!("{v}");
    } else {
        println!(
            "wrote {} ({}×{}×{} at {} m/px, {} route lanes)",
            args.output.display(),
            config.num_channels(),
            config.height,
            config.width,
            config.meters_per_pixel,
            route_lanes
        );
        for (name, c) in counts {
            println!("  {name:>18}: {c} px");
        }
    }
    Ok(())
}
