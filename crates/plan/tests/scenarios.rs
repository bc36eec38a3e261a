//! Closed-loop behaviour of the planners on synthetic scenes (the kinematic bicycle is the world's ego
//! dynamics, so these test the planning, not model mismatch).

mod common;

use common::{Rect, Scene, closed_loop, ego_box, straight_road};
use tarmac_cost::{
    Bev, ConstantWeights, CostParams, CostWeights, KinematicBicycle, SituationalWeights, World,
    channel,
};
use tarmac_plan::{
    GradCem, GradCemConfig, GradientMpc, MpcConfig, Mppi, MppiConfig, MultiStart, MultiStartConfig,
    Planner,
};

fn mpc() -> GradientMpc<KinematicBicycle> {
    GradientMpc::thesis(KinematicBicycle::default()).unwrap()
}

/// The thesis MPC weights with other lanes and offroad raised to 2: with the thesis's 0.05 the
/// cheapest answer to a stopped car is to overtake through the oncoming lane or the verge (which
/// `steers_around_an_obstacle_partly_in_its_lane` relies on), so braking needs them expensive.
fn lane_keeping_weights() -> CostWeights {
    let mut w = CostWeights::thesis_mpc();
    w.class[channel::OTHER_LANES] = 2.0;
    w.class[channel::OFFROAD] = 2.0;
    w
}

fn lane_keeping_mpc() -> GradientMpc<KinematicBicycle> {
    GradientMpc::new(
        KinematicBicycle::default(),
        CostParams::default(),
        Box::new(ConstantWeights(lane_keeping_weights())),
        MpcConfig::default(),
    )
    .unwrap()
}

#[test]
fn brakes_behind_a_stopped_vehicle() {
    let mut scene = straight_road(200.0);
    let car = Rect {
        x: 30.0,
        y: 0.0,
        yaw: 0.0,
        length: 4.9,
        width: 2.1,
    };
    scene.add(channel::VEHICLES, car);
    let mut p = lane_keeping_mpc();
    let run = closed_loop(
        &mut p,
        &scene,
        [0.0, 0.0, 0.0, 8.0],
        (150.0, 0.0, None),
        160,
    );
    for s in &run {
        assert!(
            !ego_box(&s.state).overlaps(&car),
            "collided at {:?}",
            s.state
        );
    }
    let last = run.last().unwrap().state;
    assert!(last[3] < 0.5, "still moving at {} m/s", last[3]);
    assert!(last[0] > 15.0, "stopped too early at x = {}", last[0]);
}

#[test]
fn drives_on_when_the_lane_is_free() {
    let scene = straight_road(200.0);
    let mut p = mpc();
    let run = closed_loop(&mut p, &scene, [0.0, 0.0, 0.0, 3.0], (150.0, 0.0, None), 60);
    let last = run.last().unwrap().state;
    assert!(last[3] > 5.0, "speed {}", last[3]);
    assert!(run.iter().all(|s| s.state[1].abs() < 0.5), "left its lane");
}

#[test]
fn stops_at_a_red_light_with_situational_weights() {
    let mut scene = straight_road(200.0);
    scene.add(
        channel::RED_YELLOW_LANES,
        Rect::aabb(25.0, 40.0, -1.75, 1.75),
    );
    let mut p = GradientMpc::new(
        KinematicBicycle::default(),
        CostParams::default(),
        Box::new(SituationalWeights::default()),
        MpcConfig::default(),
    )
    .unwrap();
    let run = closed_loop(
        &mut p,
        &scene,
        [0.0, 0.0, 0.0, 6.0],
        (150.0, 0.0, None),
        160,
    );
    let last = run.last().unwrap().state;
    let max_front = run
        .iter()
        .map(|s| s.state[0] + 2.45)
        .fold(f64::MIN, f64::max);
    assert!(last[3] < 0.5, "still moving at {} m/s", last[3]);
    assert!(
        max_front < 25.5,
        "front reached x = {max_front}, past the stop line at 25"
    );
    // The same scene with the constant thesis weights drives through: the rule is what stops it.
    let mut c = mpc();
    let run = closed_loop(
        &mut c,
        &scene,
        [0.0, 0.0, 0.0, 6.0],
        (150.0, 0.0, None),
        160,
    );
    assert!(run.last().unwrap().state[0] > 40.0);
}

#[test]
fn steers_around_an_obstacle_partly_in_its_lane() {
    // A parked car sticking 0.9 m into the ego lane from the right; the left (same-direction) lane
    // is free.
    let mut scene = Scene::default();
    scene
        .add(channel::ROAD, Rect::aabb(-20.0, 200.0, -1.75, 5.25))
        .add(channel::ROUTE_LANES, Rect::aabb(-20.0, 200.0, -1.75, 5.25))
        .add(channel::LANE_MARKINGS, Rect::aabb(-20.0, 200.0, 1.67, 1.83));
    let car = Rect {
        x: 30.0,
        y: -1.9,
        yaw: 0.0,
        length: 4.9,
        width: 2.1,
    };
    scene.add(channel::VEHICLES, car);
    let mut p = mpc();
    let run = closed_loop(
        &mut p,
        &scene,
        [0.0, 0.0, 0.0, 6.0],
        (150.0, 0.0, None),
        200,
    );
    for s in &run {
        assert!(
            !ego_box(&s.state).overlaps(&car),
            "collided at {:?}",
            s.state
        );
    }
    let last = run.last().unwrap().state;
    assert!(last[0] > 40.0, "did not get past the obstacle: {last:?}");
    let max_left = run.iter().map(|s| s.state[1]).fold(f64::MIN, f64::max);
    assert!(max_left > 0.3, "passed without swerving? max y {max_left}");
}

#[test]
fn plan_shape_bounds_and_warm_start() {
    let scene = straight_road(200.0);
    let mut bev = Bev::zeros(12, 192, 192, 0.2).unwrap();
    scene.render([0.0, 0.0, 0.0], &mut bev);
    let world = World::Repeated(bev.view());
    let target = tarmac_cost::Target {
        x: 50.0,
        y: 0.0,
        yaw: None,
    };
    let mut p = mpc();
    let plan = p
        .plan(&[0.0, 0.0, 0.0, 5.0], &world, &target)
        .unwrap()
        .clone();
    assert_eq!(plan.actions.len(), 10);
    assert_eq!(plan.trajectory.len(), 10);
    assert_eq!(plan.first_action, plan.actions[0]);
    assert!(
        plan.actions
            .iter()
            .flatten()
            .all(|a| (-1.0..=1.0).contains(a))
    );
    assert!(
        plan.actions[0][0] > 0.0,
        "should accelerate toward a free target"
    );
    assert!((plan.breakdown.total - plan.cost).abs() < 1e-3 * plan.cost.abs());
    assert_eq!(plan.breakdown.per_class.len(), 12);
    // Warm start: the same call again starts from the shifted solution, so it differs from a reset one.
    let again = p
        .plan(&[0.0, 0.0, 0.0, 5.0], &world, &target)
        .unwrap()
        .clone();
    p.reset();
    let fresh = p
        .plan(&[0.0, 0.0, 0.0, 5.0], &world, &target)
        .unwrap()
        .clone();
    assert_eq!(fresh, plan, "reset restores the zero initialisation");
    assert_ne!(again.actions, plan.actions);
    // Predicted frames: a horizon longer than the frames is an error.
    let frames = vec![bev.view(); 3];
    assert!(
        p.plan(&[0.0; 4], &World::Predicted(&frames), &target)
            .is_err()
    );
}

#[test]
fn sampling_planners_are_deterministic_per_seed() {
    let mut scene = straight_road(200.0);
    scene.add(
        channel::VEHICLES,
        Rect {
            x: 14.0,
            y: 0.0,
            yaw: 0.0,
            length: 4.9,
            width: 2.1,
        },
    );
    let mut bev = Bev::zeros(12, 192, 192, 0.2).unwrap();
    scene.render([0.0, 0.0, 0.0], &mut bev);
    let world = World::Repeated(bev.view());
    let target = tarmac_cost::Target {
        x: 50.0,
        y: 0.0,
        yaw: None,
    };
    let w = || Box::new(ConstantWeights(lane_keeping_weights()));
    let m = KinematicBicycle::default();
    let run = |seed: u64| {
        let mut g = GradCem::new(
            m,
            CostParams::default(),
            w(),
            GradCemConfig {
                seed,
                ..Default::default()
            },
        )
        .unwrap();
        let mut mp = Mppi::new(
            m,
            CostParams::default(),
            w(),
            MppiConfig {
                seed,
                ..Default::default()
            },
        )
        .unwrap();
        let mut ms = MultiStart::new(
            m,
            CostParams::default(),
            w(),
            MultiStartConfig {
                random_starts: 2,
                seed,
                ..Default::default()
            },
        )
        .unwrap();
        let s = [0.0, 0.0, 0.0, 6.0];
        (
            g.plan(&s, &world, &target).unwrap().clone(),
            mp.plan(&s, &world, &target).unwrap().clone(),
            ms.plan(&s, &world, &target).unwrap().clone(),
        )
    };
    let (a, b) = (run(3), run(3));
    assert_eq!(a, b);
    let c = run(4);
    assert_ne!(a.0.actions, c.0.actions);
    // With lane-keeping weights all of them brake for a vehicle 14 m ahead at 6 m/s.
    for p in [&a.0, &a.1, &a.2] {
        assert!(p.first_action[0] < 0.0, "{:?}", p.first_action);
    }
}

/// The Fig. 5.8 setting: the target is past a left corner, with offroad on the inside of the corner
/// (and a wall of offroad ahead). With our kinematic world plain gradient MPC does **not** get stuck
/// here, nor do GradCEM or multi-start (all three take the same path in exploratory runs with offroad
/// weights 0.5 and 2 and starts 6 and 12 m before the corner). Why: the target's L1 term has a
/// constant-magnitude gradient (300 per metre per step, whatever the distance), always with a forward
/// and a leftward component, while the offroad cost on the inside of the corner only acts on the
/// heatmap's 2 m lateral margin; the corner's offroad can bend the path but never cancel the pull. The
/// thesis's trap (Fig. 5.8) came with a learned world model and offroad in front of a slow ego, where
/// the speed-dependent look-ahead (`k_long_v = 2 m per m/s`) makes every throttle raise the offroad
/// cost; with a perfect world and a target whose bearing keeps a forward component, the ego keeps
/// moving. What the runs do show is the sparse-target failure the thesis also reports: the ego
/// passes the target at speed (the 0.5 s horizon sees the target only when it is within ~7 m) and
/// then stops beyond it, unable to turn back; the test stops before that.
#[test]
fn corner_with_offroad_inside_is_not_a_local_optimum_here() {
    let mut scene = Scene::default();
    scene
        .add(channel::ROAD, Rect::aabb(-30.0, 6.0, -1.75, 1.75))
        .add(channel::ROAD, Rect::aabb(-1.0, 6.0, -1.75, 60.0))
        .add(channel::ROUTE_LANES, Rect::aabb(-30.0, 6.0, -1.75, 1.75))
        .add(channel::ROUTE_LANES, Rect::aabb(-1.0, 6.0, -1.75, 60.0));
    let in_road = |s: &tarmac_cost::State| {
        let (x, y) = (s[0], s[1]);
        (x < 6.0 && y.abs() < 1.75) || (x > -1.0 && x < 6.0 && y > -1.75)
    };
    let m = KinematicBicycle::default();
    let planners: Vec<Box<dyn Planner>> = vec![
        Box::new(lane_keeping_mpc()),
        Box::new(
            GradCem::new(
                m,
                CostParams::default(),
                Box::new(ConstantWeights(lane_keeping_weights())),
                GradCemConfig::default(),
            )
            .unwrap(),
        ),
    ];
    for mut p in planners {
        let run = closed_loop(
            p.as_mut(),
            &scene,
            [-6.0, 0.0, 0.0, 0.0],
            (2.5, 25.0, None),
            80,
        );
        let last = run.last().unwrap().state;
        assert!(
            last[1] > 15.0 && last[3] > 3.0,
            "{} stuck at {last:?}",
            p.name()
        );
        let outside = run.iter().filter(|s| !in_road(&s.state)).count();
        assert!(
            outside <= 12,
            "{} cut the corner for {outside} steps",
            p.name()
        );
    }
}
