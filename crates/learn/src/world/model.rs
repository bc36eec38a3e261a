//! The conditional VAE of thesis Fig. 4.3 in burn.
//!
//! Frames are `C × S × S` (`S` divisible by 8), values in `[0, 1]`. Per step:
//! - a per-frame convolutional stem (three 4×4 stride-2 convolutions, `S → S/8`) encodes every
//!   context frame; the **past encoder** `h_α1` fuses the `N` stems (concatenated along channels,
//!   a 1×1 then a 3×3 convolution) into the past feature map `P` (`4w × S/8 × S/8`);
//! - the **future encoder** `h_α2` is a second stem on the frame to predict, projected to `P`'s
//!   channels and *summed* with `P` (thesis §4.2.2);
//! - the **posterior** `q_φ(z | past, future)` and the learned **prior** `p_θ(z | past)` are 3×3
//!   convolutions averaged over space, giving the mean and log-variance of a global latent `z`
//!   (`latent` numbers per sample). A global latent (as in SVG-LP, Denton & Fergus 2018) carries
//!   the future's uncertainty but is too small to carry *where* every vehicle will be: a first
//!   version with a spatial `latent × S/8 × S/8` latent learnt to read the vehicles of the true
//!   future out of the posterior (at β = 1e-4 the KL cost of that is negligible), and with `z`
//!   from the prior at inference it predicted almost no vehicles (vehicle IoU 0.01 after 600 steps);
//! - the **decoder** takes `[P, z]` (z tiled over space) and upsamples with transposed
//!   convolutions back to `S`, concatenating the stem features of the newest context frame at
//!   `S/4` and `S/2`, and at full resolution the newest frame itself before a last 3×3
//!   convolution (the conditioning on the past that keeps the scene sharp and makes "the world as
//!   it is, moved a little" easy to express); it outputs per-channel logits. Optionally
//!   ([`WorldModelConfig::persistence_logit`]) those logits are offset towards the newest frame,
//!   so that the decoder learns the change from the scene as it is: the thesis's decoder, trained
//!   briefly on a CPU, predicted vehicles worse than repeating the last frame does. With a
//!   transport head ([`WorldModelConfig::transport`]) the offset points instead at the newest
//!   frame moved by learned per-pixel `K × K` weights (dynamic filters), so moving a vehicle is a
//!   change of weights rather than of every logit it covers; the residual head then starts at
//!   zero, so a fresh model predicts the newest frame moved by the transport's initial weights
//!   (~98 % of each pixel in place).
//!
//! The stem of a frame is computed once and reused while the frame stays in the context window of
//! an unroll ([`Context`]), so a `T`-step unroll encodes `N + 2T` frames, not `T·(N + 1)`.
//! Loss: per-channel binary cross-entropy (optionally with positive weights for rare channels)
//! plus `β·KL(q ‖ p)` (β = 1e-4), summed over the unrolled steps (thesis eq. 4.21–4.22).

use burn::module::{Module, ModuleMapper, Param, ParamId};
use burn::nn::PaddingConfig2d;
use burn::nn::conv::{Conv2d, Conv2dConfig, ConvTranspose2d, ConvTranspose2dConfig};
use burn::tensor::activation::{leaky_relu, log_sigmoid, sigmoid};
use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};

use crate::error::{LearnError, Result};
use crate::world::motion::{ConstantVelocity, Extrapolation};

/// Negative slope of the leaky ReLUs.
const SLOPE: f64 = 0.2;

/// The architecture of a world model: what a checkpoint must match.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldModelConfig {
    /// Names of the modelled BEV channels, in model order (SPEC §1 names).
    pub channels: Vec<String>,
    /// Frame side `S` in pixels (divisible by 8).
    pub size: usize,
    /// Metres per pixel of the frames.
    pub meters_per_pixel: f64,
    /// Context horizon `N`.
    pub context: usize,
    /// Base width `w` of the convolutions (stems `w, 2w, w`; past features `4w`).
    pub width: usize,
    /// Size of the global latent `z`.
    pub latent: usize,
    /// Offset of the decoder's logits towards the newest context frame: `+k` where it is on, `−k`
    /// where it is off (linear in between), so a fresh model predicts the scene as it is (the
    /// persistence baseline) and learns only the change. 0, the default, is the thesis's decoder.
    #[serde(default)]
    pub persistence_logit: f64,
    /// Side `K` of a learned per-pixel transport of the newest frame (0: off; odd, 3–7): each
    /// pixel of each channel takes a softmax-weighted mix of its `K × K` neighbourhood in the
    /// newest frame (the dynamic filters of De Brabandere et al. 2016 / CDNA of Finn et al.
    /// 2016), and the persistence offset points at that moved frame instead of the newest one.
    /// A fresh model starts from the identity (the offset's persistence); moving a vehicle is
    /// then a change of a few weights, not a redrawing of its pixels. Needs a positive
    /// `persistence_logit`.
    #[serde(default)]
    pub transport: usize,
    /// With the transport: also give its head the newest frame minus the frame this many steps
    /// before it (0: off; below `context`), the full-resolution evidence of which way each
    /// vehicle moves that the past encoder's `S/8` features blur.
    #[serde(default)]
    pub motion_lag: usize,
    /// Anchor the persistence offset (and the transport) at the newest frame with its vehicles
    /// moved on at constant velocity ([`crate::world::motion`]), tracked once from the real
    /// context frames, instead of at the newest frame: the decoder then learns what constant
    /// velocity gets wrong. Needs a positive `persistence_logit` and a `vehicles` channel.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub velocity_anchor: Option<ConstantVelocity>,
}

impl WorldModelConfig {
    /// Checks the sizes a model can be built with.
    pub fn validate(&self) -> std::result::Result<(), String> {
        if self.channels.is_empty() {
            return Err("no channels".into());
        }
        if self.size < 8 || !self.size.is_multiple_of(8) {
            return Err(format!(
                "frame size {} must be a positive multiple of 8",
                self.size
            ));
        }
        if self.context == 0 || self.width == 0 || self.latent == 0 {
            return Err("context, width and latent must be positive".into());
        }
        use crate::limits::*;
        at_most("channels", self.channels.len(), MAX_CHANNELS)?;
        at_most("size", self.size, MAX_FRAME_SIZE)?;
        at_most("context", self.context, MAX_HORIZON)?;
        at_most("width", self.width, MAX_WORLD_WIDTH)?;
        at_most("latent", self.latent, MAX_LATENT)?;
        if !(self.meters_per_pixel.is_finite() && self.meters_per_pixel > 0.0) {
            return Err(format!("bad meters_per_pixel {}", self.meters_per_pixel));
        }
        check_decoder(
            self.persistence_logit,
            self.transport,
            self.motion_lag,
            self.context,
        )?;
        fits_in_memory(
            &format!(
                "one window of {} frames of {}² px at width {}",
                self.context, self.size, self.width
            ),
            self.frame_activation_bytes()
                .and_then(|b| b.checked_mul(self.context as u64)),
        )?;
        if let Some(cv) = &self.velocity_anchor {
            if self.persistence_logit <= 0.0 {
                return Err("`velocity_anchor` needs a positive `persistence_logit`".into());
            }
            if self.vehicle_channel().is_none() {
                return Err("`velocity_anchor` needs a `vehicles` channel".into());
            }
            if !cv.is_valid() || cv.lag >= self.context {
                return Err(format!(
                    "velocity anchor lag {} must be in 1..{} (the context), its spacing {} in \
                     1..=lag and its search ({} px per frame) positive",
                    cv.lag, self.context, cv.every, cv.reach
                ));
            }
        }
        Ok(())
    }

    /// A lower bound of the bytes one frame's forward pass holds: the first stem convolution's
    /// `w × (S/2)²` output and the decoded `C × S²` logits, as `f32` (`None` on overflow). A
    /// window holds `N` of them, a training batch `B × (N + T)`.
    pub fn frame_activation_bytes(&self) -> Option<u64> {
        let pixels = crate::limits::product(&[self.size, self.size])?;
        let stem = pixels.checked_mul(self.width as u64)? / 4;
        stem.checked_add(pixels.checked_mul(self.num_channels() as u64)?)?
            .checked_mul(4)
    }

    /// Index of the `vehicles` channel, if modelled.
    pub fn vehicle_channel(&self) -> Option<usize> {
        self.channels.iter().position(|c| c == "vehicles")
    }

    /// Number of modelled channels `C`.
    pub fn num_channels(&self) -> usize {
        self.channels.len()
    }
}

fn conv(cin: usize, cout: usize, k: usize, stride: usize, device: &Device) -> Conv2d {
    let pad = if stride == 2 { 1 } else { k / 2 };
    Conv2dConfig::new([cin, cout], [k, k])
        .with_stride([stride, stride])
        .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
        .init(device)
}

/// Checks the decoder settings of [`WorldModelConfig`] (shared with the training configuration,
/// which names the same fields): `persistence_logit ≥ 0`, `transport` 0 or odd in 3–7 and only
/// with a positive offset, `motion_lag` only with the transport and below the context `N`.
pub(crate) fn check_decoder(
    persistence_logit: f64,
    transport: usize,
    motion_lag: usize,
    context: usize,
) -> std::result::Result<(), String> {
    if !(persistence_logit.is_finite() && persistence_logit >= 0.0) {
        return Err(format!(
            "`persistence_logit` {persistence_logit} must be finite and non-negative"
        ));
    }
    if transport != 0 {
        if !(3..=7).contains(&transport) || transport.is_multiple_of(2) {
            return Err(format!(
                "`transport` {transport} must be 0 (off) or odd in 3..=7"
            ));
        }
        if persistence_logit <= 0.0 {
            return Err("`transport` needs a positive `persistence_logit`".into());
        }
    }
    if motion_lag != 0 && (transport == 0 || motion_lag >= context) {
        return Err(format!(
            "`motion_lag` {motion_lag} needs `transport` and must be below `context` {context}"
        ));
    }
    Ok(())
}

/// A 3×3 convolution whose weights and bias start at zero.
fn zero_conv(cin: usize, cout: usize, device: &Device) -> Conv2d {
    Conv2dConfig::new([cin, cout], [3, 3])
        .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
        .with_initializer(burn::nn::Initializer::Zeros)
        .init(device)
}

fn up(cin: usize, cout: usize, device: &Device) -> ConvTranspose2d {
    ConvTranspose2dConfig::new([cin, cout], [4, 4])
        .with_stride([2, 2])
        .with_padding([1, 1])
        .init(device)
}

/// Renumbers parameters `base, base + 1, …` in the order the module visits them.
pub(crate) struct SequentialIds(pub(crate) u64);

impl ModuleMapper for SequentialIds {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let (_, value, mapper) = param.consume();
        self.0 += 1;
        Param::from_mapped_value(ParamId::from(self.0), value, mapper)
    }
}

/// Runs `init` (which draws a module's initial weights; burn draws lazily, so `init` must also
/// touch every parameter, as renumbering them does) with burn's backend RNG seeded with `seed`,
/// under a lock that every model construction of this crate shares: the RNG is process-global,
/// and two models built at once on different threads would otherwise draw from each other's
/// sequence.
pub(crate) fn with_seeded_init<T>(device: &Device, seed: u64, init: impl FnOnce() -> T) -> T {
    static INIT: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _guard = INIT
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    device.seed(seed);
    init()
}

/// A frame's stem features at `S/2`, `S/4` and `S/8`.
#[derive(Debug, Clone)]
pub struct Stem {
    /// `[B, w, S/2, S/2]`.
    pub half: Tensor<4>,
    /// `[B, 2w, S/4, S/4]`.
    pub quarter: Tensor<4>,
    /// `[B, w, S/8, S/8]`.
    pub eighth: Tensor<4>,
}

/// Three 4×4 stride-2 convolutions.
#[derive(Module, Debug)]
pub struct StemNet {
    c1: Conv2d,
    c2: Conv2d,
    c3: Conv2d,
}

impl StemNet {
    fn new(cin: usize, w: usize, device: &Device) -> Self {
        Self {
            c1: conv(cin, w, 4, 2, device),
            c2: conv(w, 2 * w, 4, 2, device),
            c3: conv(2 * w, w, 4, 2, device),
        }
    }

    /// The stem of `frame [B, C, S, S]`.
    pub fn forward(&self, frame: Tensor<4>) -> Stem {
        let half = leaky_relu(self.c1.forward(frame), SLOPE);
        let quarter = leaky_relu(self.c2.forward(half.clone()), SLOPE);
        let eighth = leaky_relu(self.c3.forward(quarter.clone()), SLOPE);
        Stem {
            half,
            quarter,
            eighth,
        }
    }
}

/// The conditional VAE (see the module docs).
#[derive(Module, Debug)]
pub struct WorldModel {
    past_stem: StemNet,
    fuse_1x1: Conv2d,
    fuse_3x3: Conv2d,
    future_stem: StemNet,
    future_proj: Conv2d,
    posterior: Conv2d,
    prior_hidden: Conv2d,
    prior: Conv2d,
    dec_in: Conv2d,
    dec_up1: ConvTranspose2d,
    dec_c1: Conv2d,
    dec_up2: ConvTranspose2d,
    dec_c2: Conv2d,
    dec_up3: ConvTranspose2d,
    dec_out: Conv2d,
    /// [`WorldModelConfig::persistence_logit`] (a setting, not a weight).
    #[module(skip)]
    persistence_logit: f64,
    /// The transport head: `K²·C` weight logits per pixel (`k·C + c`: offset `k` of channel
    /// `c`), from the decoder's last features and the newest frame. Last in the struct, so a
    /// model without it numbers its parameters as before.
    dec_transport: Option<Conv2d>,
    /// [`WorldModelConfig::transport`].
    #[module(skip)]
    transport: usize,
    /// [`WorldModelConfig::motion_lag`].
    #[module(skip)]
    motion_lag: usize,
    /// [`WorldModelConfig::velocity_anchor`] and the channel it moves.
    #[module(skip)]
    velocity_anchor: Option<(ConstantVelocity, usize)>,
}

/// Logit added to the centre offset of the transport weights, so that a fresh transport head
/// keeps ~98 % of each pixel in place (`e⁶ / (e⁶ + 8)` for `K = 3`).
const TRANSPORT_CENTRE_LOGIT: f64 = 6.0;

/// Mean and log-variance of a diagonal Gaussian over the latent, `[B, Z, 1, 1]` each.
#[derive(Debug, Clone)]
pub struct Gaussian {
    /// Mean.
    pub mean: Tensor<4>,
    /// Log-variance.
    pub log_var: Tensor<4>,
}

impl Gaussian {
    /// `mean + σ·ε` (the reparameterisation trick); `eps` has the latent's shape.
    pub fn sample(&self, eps: Tensor<4>) -> Tensor<4> {
        self.mean.clone() + self.log_var.clone().mul_scalar(0.5).exp() * eps
    }

    /// `KL(self ‖ other)` summed over the latent, per sample: `[B]`.
    pub fn kl(&self, other: &Gaussian) -> Tensor<1> {
        let [b, ..] = self.mean.dims();
        let d = self.mean.clone() - other.mean.clone();
        let term = (other.log_var.clone() - self.log_var.clone())
            + (self.log_var.clone().exp() + d.clone() * d) / other.log_var.clone().exp();
        let term = term.sub_scalar(1.0);
        term.mul_scalar(0.5)
            .reshape([b as i32, -1])
            .sum_dim(1)
            .reshape([b])
    }
}

/// The context window of an unroll: the stems of its `N` frames, oldest first, and the newest
/// frame itself.
#[derive(Debug, Clone)]
pub struct Context {
    stems: Vec<Stem>,
    /// The window's frames, oldest first.
    frames: Vec<Tensor<4>>,
    /// With a velocity anchor: the tracks of the context the window was built from.
    extrapolation: Option<Extrapolation>,
    /// Frames pushed since the window was built (the step being predicted is one more).
    pushed: usize,
}

impl Context {
    /// Number of frames in the window.
    pub fn len(&self) -> usize {
        self.stems.len()
    }

    /// Whether the window is empty (never, for a built context).
    pub fn is_empty(&self) -> bool {
        self.stems.is_empty()
    }

    /// The stem of the newest frame (the decoder's skip features).
    pub fn newest(&self) -> &Stem {
        self.stems.last().expect("a context holds N >= 1 frames")
    }

    /// The newest frame itself.
    fn newest_frame(&self) -> &Tensor<4> {
        self.frames.last().expect("a context holds N >= 1 frames")
    }
}

/// The outcome of one predicted step.
#[derive(Debug, Clone)]
pub struct StepOutput {
    /// Per-channel logits of the predicted frame, `[B, C, S, S]`.
    pub logits: Tensor<4>,
    /// The prior `p(z | past)`.
    pub prior: Gaussian,
    /// The posterior `q(z | past, future)` when the true future was given.
    pub posterior: Option<Gaussian>,
}

impl WorldModel {
    /// A freshly initialised model of `config` on `device`, its initial weights drawn from a
    /// generator seeded with `seed` (burn's backend RNG is process-global, so the draw holds a
    /// lock that every model construction in this crate shares).
    pub fn new(config: &WorldModelConfig, device: &Device, seed: u64) -> Result<Self> {
        config.validate().map_err(|message| LearnError::Model {
            path: "<world model config>".into(),
            message,
        })?;
        let (c, w, n, z) = (
            config.num_channels(),
            config.width,
            config.context,
            config.latent,
        );
        let p = 4 * w;
        // burn draws a parameter's initial values lazily, on first use: the renumbering below is
        // that first use, so it runs under the seeded lock too (parameter ids in visiting order,
        // so that an optimiser state saved by one process matches the parameters of a model
        // rebuilt by another when resuming a run).
        let model = with_seeded_init(device, seed, || {
            Self {
                past_stem: StemNet::new(c, w, device),
                fuse_1x1: conv(n * w, p, 1, 1, device),
                fuse_3x3: conv(p, p, 3, 1, device),
                future_stem: StemNet::new(c, w, device),
                future_proj: conv(w, p, 1, 1, device),
                posterior: conv(p, 2 * z, 3, 1, device),
                prior_hidden: conv(p, p, 3, 1, device),
                prior: conv(p, 2 * z, 3, 1, device),
                dec_in: conv(p + z, p, 3, 1, device),
                dec_up1: up(p, 2 * w, device),
                dec_c1: conv(4 * w, 2 * w, 3, 1, device),
                dec_up2: up(2 * w, w, device),
                dec_c2: conv(2 * w, w, 3, 1, device),
                dec_up3: up(w, w, device),
                // With the transport the residual head starts at zero (as the last layers of
                // residual networks do), so a fresh model predicts the newest frame moved by the
                // transport head's initial weights: its centre bias plus a small random
                // convolution, ~98 % of each pixel in place.
                dec_out: if config.transport > 0 {
                    zero_conv(w + c, c, device)
                } else {
                    conv(w + c, c, 3, 1, device)
                },
                persistence_logit: config.persistence_logit,
                dec_transport: (config.transport > 0).then(|| {
                    let motion = if config.motion_lag > 0 { c } else { 0 };
                    conv(w + c + motion, c * config.transport.pow(2), 3, 1, device)
                }),
                transport: config.transport,
                motion_lag: config.motion_lag,
                velocity_anchor: config.velocity_anchor.zip(config.vehicle_channel()),
            }
            .map(&mut SequentialIds(0x3a_0000))
        });
        Ok(model)
    }

    /// The context of `frames`: `N` tensors `[B, C, S, S]`, oldest first.
    pub fn context(&self, frames: &[Tensor<4>]) -> Context {
        Context {
            frames: frames.to_vec(),
            stems: frames
                .iter()
                .map(|f| self.past_stem.forward(f.clone()))
                .collect(),
            extrapolation: self
                .velocity_anchor
                .map(|(cv, channel)| Extrapolation::of(&cv, frames, channel)),
            pushed: 0,
        }
    }

    /// Slides the window: drops the oldest frame, appends `frame` (`[B, C, S, S]`, probabilities
    /// or 0/1).
    pub fn push(&self, ctx: &mut Context, frame: Tensor<4>) {
        ctx.stems.remove(0);
        ctx.stems.push(self.past_stem.forward(frame.clone()));
        ctx.frames.remove(0);
        ctx.frames.push(frame);
        ctx.pushed += 1;
    }

    /// The past encoder's feature map `P`, `[B, 4w, S/8, S/8]`.
    pub fn past(&self, ctx: &Context) -> Tensor<4> {
        let cat = Tensor::cat(ctx.stems.iter().map(|s| s.eighth.clone()).collect(), 1);
        let h = leaky_relu(self.fuse_1x1.forward(cat), SLOPE);
        leaky_relu(self.fuse_3x3.forward(h), SLOPE)
    }

    /// The past features as one vector per sample: `P` averaged over a `grid × grid` of cells
    /// (`grid` 1: over the whole frame), flattened channel-major, `[B, 4w·grid²]`: what the
    /// policy network takes as its world input. A grid keeps *where* things are (a red light
    /// ahead in the ego's lane, a car beside it) that a global average mixes away.
    pub fn past_features(&self, ctx: &Context, grid: usize) -> Tensor<2> {
        let p = self.past(ctx);
        let [b, c, ..] = p.dims();
        let g = grid.max(1);
        burn::tensor::module::adaptive_avg_pool2d(p, [g, g]).reshape([b, c * g * g])
    }

    /// [`WorldModel::past_features`] of the context `frames` (`N` tensors `[B, C, S, S]`, oldest
    /// first) in one pass: the `N` frames go through the stem as one batch of `N·B` (one call of
    /// each convolution instead of `N`, which is what a control step pays for), the same numbers
    /// as `past_features(&context(frames), grid)`.
    pub fn past_features_of(&self, frames: &[Tensor<4>], grid: usize) -> Tensor<2> {
        let n = frames.len();
        let [b, ..] = frames[0].dims();
        let eighth = self
            .past_stem
            .forward(Tensor::cat(frames.to_vec(), 0))
            .eighth;
        let [_, w, h, wd] = eighth.dims();
        let cat = eighth
            .reshape([n, b, w, h, wd])
            .swap_dims(0, 1)
            .reshape([b, n * w, h, wd]);
        let fused = leaky_relu(self.fuse_1x1.forward(cat), SLOPE);
        let p = leaky_relu(self.fuse_3x3.forward(fused), SLOPE);
        let [_, c, ..] = p.dims();
        let g = grid.max(1);
        burn::tensor::module::adaptive_avg_pool2d(p, [g, g]).reshape([b, c * g * g])
    }

    /// The Gaussian of a head's output `[B, 2Z, S/8, S/8]`, averaged over space.
    fn gaussian(&self, conv_out: Tensor<4>) -> Gaussian {
        let [b, two_z, ..] = conv_out.dims();
        let z = two_z / 2;
        let conv_out = conv_out.mean_dims(&[2, 3]).reshape([b, two_z, 1, 1]);
        Gaussian {
            mean: conv_out.clone().narrow(1, 0, z),
            // Bounded log-variance keeps `exp` finite early in training.
            log_var: conv_out.narrow(1, z, z).clamp(-10.0, 6.0),
        }
    }

    /// The learned prior `p(z | past)`.
    pub fn prior(&self, past: &Tensor<4>) -> Gaussian {
        let h = leaky_relu(self.prior_hidden.forward(past.clone()), SLOPE);
        self.gaussian(self.prior.forward(h))
    }

    /// The posterior `q(z | past, future)`.
    pub fn posterior(&self, past: &Tensor<4>, future: Tensor<4>) -> Gaussian {
        let f = self
            .future_proj
            .forward(self.future_stem.forward(future).eighth);
        let h = leaky_relu(past.clone() + f, SLOPE);
        self.gaussian(self.posterior.forward(h))
    }

    /// Decodes `[P, z]` (`z` `[B, Z, 1, 1]`, tiled over space) with the newest context frame and
    /// its stem as skips: logits `[B, C, S, S]`.
    pub fn decode(&self, past: Tensor<4>, z: Tensor<4>, ctx: &Context) -> Tensor<4> {
        let newest = ctx.newest();
        let [b, _, h8, w8] = past.dims();
        let [_, zc, ..] = z.dims();
        let z = z.expand([b, zc, h8, w8]);
        let h = leaky_relu(self.dec_in.forward(Tensor::cat(vec![past, z], 1)), SLOPE);
        let h = leaky_relu(self.dec_up1.forward(h), SLOPE);
        let h = Tensor::cat(vec![h, newest.quarter.clone()], 1);
        let h = leaky_relu(self.dec_c1.forward(h), SLOPE);
        let h = leaky_relu(self.dec_up2.forward(h), SLOPE);
        let h = Tensor::cat(vec![h, newest.half.clone()], 1);
        let h = leaky_relu(self.dec_c2.forward(h), SLOPE);
        let h = leaky_relu(self.dec_up3.forward(h), SLOPE);
        let newest_frame = ctx.newest_frame().clone();
        let features = Tensor::cat(vec![h, newest_frame.clone()], 1);
        let logits = self.dec_out.forward(features.clone());
        let k = self.persistence_logit;
        if k == 0.0 {
            return logits;
        }
        let base = match &ctx.extrapolation {
            Some(e) => e.frame(ctx.pushed + 1),
            None => newest_frame.clone(),
        };
        let anchor = match &self.dec_transport {
            Some(head) => {
                let input = if self.motion_lag > 0 {
                    let lagged = &ctx.frames[ctx.frames.len() - 1 - self.motion_lag];
                    let motion = newest_frame.clone() - lagged.clone();
                    Tensor::cat(vec![features, motion], 1)
                } else {
                    features
                };
                transport(base, head.forward(input), self.transport)
            }
            None => base,
        };
        logits + anchor.mul_scalar(2.0 * k).sub_scalar(k)
    }

    /// One step: with `future` (training) `z` is drawn from the posterior, without it (inference)
    /// from the prior; `eps` is the standard-normal draw (`[B, Z, S/8, S/8]`).
    pub fn step(&self, ctx: &Context, future: Option<Tensor<4>>, eps: Tensor<4>) -> StepOutput {
        let past = self.past(ctx);
        let prior = self.prior(&past);
        let posterior = future.map(|f| self.posterior(&past, f));
        let z = posterior.as_ref().unwrap_or(&prior).sample(eps);
        StepOutput {
            logits: self.decode(past, z, ctx),
            prior,
            posterior,
        }
    }
}

/// Moves `frame [B, C, S, S]` by per-pixel weights: output pixel `(c, y, x)` is
/// `Σ_k softmax_k(weight_logits)·frame[c, y + dy_k, x + dx_k]` over the `K × K` offsets
/// (`weight_logits [B, K²·C, S, S]`, offset-major; the edge pixels repeat beyond the border, so
/// a road that runs out of the frame stays a road). A convex mix of the frame's own pixels, so
/// the result stays in `[0, 1]`.
fn transport(frame: Tensor<4>, weight_logits: Tensor<4>, side: usize) -> Tensor<4> {
    let [b, c, h, w] = frame.dims();
    let r = side / 2;
    let device = frame.device();
    let padded = frame.pad([(r, r), (r, r)], burn::tensor::ops::PadMode::Edge);
    let shifted: Vec<Tensor<4>> = (0..side)
        .flat_map(|dy| (0..side).map(move |dx| (dy, dx)))
        .map(|(dy, dx)| padded.clone().slice([0..b, 0..c, dy..dy + h, dx..dx + w]))
        .collect();
    let shifted = Tensor::stack::<5>(shifted, 1);
    let centre = side * side / 2;
    let bias: Vec<f32> = (0..side * side)
        .map(|k| {
            if k == centre {
                TRANSPORT_CENTRE_LOGIT as f32
            } else {
                0.0
            }
        })
        .collect();
    let bias = Tensor::<1>::from_data(burn::tensor::TensorData::new(bias, [side * side]), &device)
        .reshape([1, side * side, 1, 1, 1]);
    let weights = burn::tensor::activation::softmax(
        weight_logits.reshape([b, side * side, c, h, w]) + bias,
        1,
    );
    (weights * shifted).sum_dim(1).reshape([b, c, h, w])
}

/// Per-channel binary cross-entropy with logits, each channel's mean over batch and pixels, then
/// summed over channels; `pos_weight[c]` multiplies the loss of channel `c`'s positive pixels.
/// Returns `[C]` (per channel) so callers can log the channels separately. With `mask`
/// (`[B, 1, S, S]`, 0/1) only the pixels where it is 1 count (still divided by all pixels).
pub fn bce_per_channel(
    logits: Tensor<4>,
    target: Tensor<4>,
    pos_weight: &[f32],
    mask: Option<&Tensor<4>>,
) -> Tensor<1> {
    let [_, c, ..] = logits.dims();
    let device = logits.device();
    let pos = log_sigmoid(logits.clone());
    let neg = log_sigmoid(logits.neg());
    let w = Tensor::<1>::from_data(
        burn::tensor::TensorData::new(pos_weight.to_vec(), [c]),
        &device,
    )
    .reshape([1, c, 1, 1]);
    let loss = (target.clone() * pos * w + target.neg().add_scalar(1.0) * neg).neg();
    let loss = match mask {
        Some(m) => loss * m.clone(),
        None => loss,
    };
    loss.mean_dims(&[0, 2, 3]).reshape([c])
}

/// Per channel, the soft IoU of probabilities `p` against a 0/1 `target` (both `[B, C, S, S]`)
/// over the batch and pixels, `Σ p·t / Σ (p + t − p·t)` (1 where both are empty): the IoU itself
/// where `p` is 0/1, and differentiable; with `mask` (`[B, 1, S, S]`, 0/1) over its pixels only.
/// Returns `[C]`.
pub fn soft_iou_per_channel(
    p: Tensor<4>,
    target: Tensor<4>,
    mask: Option<&Tensor<4>>,
) -> Tensor<1> {
    let [_, c, ..] = p.dims();
    let (p, target) = match mask {
        Some(m) => (p * m.clone(), target * m.clone()),
        None => (p, target),
    };
    let both = p.clone() * target.clone();
    let inter = both.clone().sum_dims(&[0, 2, 3]).reshape([c]);
    let union = (p + target - both).sum_dims(&[0, 2, 3]).reshape([c]);
    (inter.add_scalar(1e-3)) / (union.add_scalar(1e-3))
}

/// Probabilities from logits.
pub fn probabilities(logits: Tensor<4>) -> Tensor<4> {
    sigmoid(logits)
}

#[cfg(test)]
mod tests;
