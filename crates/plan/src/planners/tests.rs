use super::*;
use tarmac_cost::{Bev, KinematicBicycle, channel};

/// An all-road 12 × 192 × 192 frame: only the target, the jerk terms and the road's weight
/// shape the cost.
fn open_road() -> Bev {
    let (h, w) = (192, 192);
    let mut bev = Bev::zeros(12, h, w, 0.2).expect("frame");
    bev.data_mut()[channel::ROAD * h * w..(channel::ROAD + 1) * h * w].fill(1);
    bev
}

const STATE: State = [0.0, 0.0, 0.0, 3.0];
const TARGET: Target = Target {
    x: 8.0,
    y: 1.5,
    yaw: Some(0.2),
};

fn mpc(iterations: usize) -> GradientMpc<KinematicBicycle> {
    GradientMpc::new(
        KinematicBicycle::default(),
        CostParams::default(),
        Box::new(ConstantWeights(CostWeights::thesis_mpc())),
        MpcConfig {
            iterations,
            warm_start: false,
            ..MpcConfig::default()
        },
    )
    .expect("planner")
}

/// A good prior: the converged gradient-MPC solution of the scene.
fn good_prior(bev: &Bev) -> Vec<Action> {
    let mut p = mpc(300);
    p.plan(&STATE, &World::Repeated(bev.view()), &TARGET)
        .expect("plan")
        .actions
        .clone()
}

fn plan_of(p: &mut dyn Planner, bev: &Bev) -> Plan {
    p.plan(&STATE, &World::Repeated(bev.view()), &TARGET)
        .expect("plan")
        .clone()
}

/// A planner started from a good prior ends lower than from its own start, with few
/// iterations; the prior is forgotten after one call.
fn prior_helps_and_is_forgotten(make: &dyn Fn() -> Box<dyn Planner>) {
    let bev = open_road();
    let prior = good_prior(&bev);
    let plain = plan_of(make().as_mut(), &bev);
    let mut p = make();
    p.set_prior(&prior);
    let primed = plan_of(p.as_mut(), &bev);
    assert!(
        primed.cost < plain.cost - 1.0,
        "{}: prior {} vs plain {}",
        p.name(),
        primed.cost,
        plain.cost
    );
    // Second call: no prior, no warm start (MPC) or the warm start of the primed plan; for the
    // cold-start MPC it must equal the plain plan exactly.
    if p.name() == "mpc" {
        assert_eq!(plan_of(p.as_mut(), &bev), plain);
    }
}

#[test]
fn mpc_prior_helps_and_is_forgotten() {
    prior_helps_and_is_forgotten(&|| Box::new(mpc(2)));
}

#[test]
fn gradcem_prior_helps() {
    prior_helps_and_is_forgotten(&|| {
        Box::new(
            GradCem::new(
                KinematicBicycle::default(),
                CostParams::default(),
                Box::new(ConstantWeights(CostWeights::thesis_mpc())),
                GradCemConfig {
                    population: 4,
                    cem_iterations: 1,
                    grad_iterations: 1,
                    elites: 2,
                    ..GradCemConfig::default()
                },
            )
            .expect("planner"),
        )
    });
}

#[test]
fn mppi_prior_helps() {
    prior_helps_and_is_forgotten(&|| {
        Box::new(
            Mppi::new(
                KinematicBicycle::default(),
                CostParams::default(),
                Box::new(ConstantWeights(CostWeights::thesis_mpc())),
                MppiConfig {
                    samples: 16,
                    iterations: 1,
                    ..MppiConfig::default()
                },
            )
            .expect("planner"),
        )
    });
}

#[test]
fn multistart_prior_is_one_more_start() {
    prior_helps_and_is_forgotten(&|| {
        Box::new(
            MultiStart::new(
                KinematicBicycle::default(),
                CostParams::default(),
                Box::new(ConstantWeights(CostWeights::thesis_mpc())),
                MultiStartConfig {
                    mpc: MpcConfig {
                        iterations: 2,
                        ..MpcConfig::default()
                    },
                    constant_starts: vec![[1.0, 0.0]],
                    ..MultiStartConfig::default()
                },
            )
            .expect("planner"),
        )
    });
}

/// A prior costlier than zeros is not chosen: the plan is the plain plan, bit for bit.
#[test]
fn worse_prior_is_not_chosen() {
    let bev = open_road();
    let plain = plan_of(&mut mpc(2), &bev);
    let mut p = mpc(2);
    let bad = vec![[-1.0, -1.0]; 10];
    let world = World::Repeated(bev.view());
    p.core.prepare(&STATE, &world, &TARGET).expect("prepare");
    let zeros = p.core.engine.cost(&p.core.model, &STATE, &[[0.0; 2]; 10]);
    let worse = p.core.engine.cost(&p.core.model, &STATE, &bad);
    assert!(worse.expect("cost") > zeros.expect("cost"));
    p.set_prior(&bad);
    assert_eq!(plan_of(&mut p, &bev), plain);
}

/// Components are clamped to [-1, 1] before use.
#[test]
fn prior_is_clamped() {
    let bev = open_road();
    let mut a = mpc(2);
    a.set_prior(&[[4.0, 0.0]; 10]);
    let mut b = mpc(2);
    b.set_prior(&[[1.0, 0.0]; 10]);
    let (pa, pb) = (plan_of(&mut a, &bev), plan_of(&mut b, &bev));
    assert_eq!(pa, pb);
    assert_ne!(
        pa,
        plan_of(&mut mpc(2), &bev),
        "the full-throttle prior is used"
    );
}

/// A prior of the wrong length or with NaN fails that call only; reset drops a pending prior.
#[test]
fn bad_priors_fail_once() {
    let bev = open_road();
    let world = World::Repeated(bev.view());
    let mut p = mpc(2);
    p.set_prior(&[[0.0; 2]; 3]);
    assert_eq!(
        p.plan(&STATE, &world, &TARGET).unwrap_err(),
        PlanError::PriorLength {
            expected: 10,
            got: 3
        }
    );
    assert!(p.plan(&STATE, &world, &TARGET).is_ok());
    let mut nan = vec![[0.0; 2]; 10];
    nan[4][1] = f64::NAN;
    p.set_prior(&nan);
    let e = p.plan(&STATE, &world, &TARGET).unwrap_err();
    assert!(
        matches!(e, PlanError::PriorNotFinite { index: 4, .. }),
        "{e}"
    );
    p.set_prior(&[[0.0; 2]; 3]);
    p.reset();
    assert!(p.plan(&STATE, &world, &TARGET).is_ok());
    for mut q in [
        Box::new(
            Mppi::new(
                KinematicBicycle::default(),
                CostParams::default(),
                Box::new(ConstantWeights(CostWeights::thesis_mpc())),
                MppiConfig::default(),
            )
            .expect("planner"),
        ) as Box<dyn Planner>,
        Box::new(
            MultiStart::new(
                KinematicBicycle::default(),
                CostParams::default(),
                Box::new(ConstantWeights(CostWeights::thesis_mpc())),
                MultiStartConfig::default(),
            )
            .expect("planner"),
        ),
    ] {
        q.set_prior(&[[0.0; 2]; 11]);
        assert!(matches!(
            q.plan(&STATE, &world, &TARGET),
            Err(PlanError::PriorLength { got: 11, .. })
        ));
    }
}
