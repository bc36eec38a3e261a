//! Release-build timings (ignored by default; they check nothing but that the benchmarks run):
//! `cargo test -p tarmac-plan --release --test timing -- --ignored --nocapture`.

#[test]
#[ignore = "timing run; use --release -- --ignored --nocapture"]
fn print_timings() {
    for r in tarmac_plan::bench::run().unwrap() {
        println!(
            "{} {:.3} {} (grad evals {}, T {}, {:?}, reps {}, threads 1)",
            r.name, r.value, r.unit, r.gradient_evaluations, r.horizon, r.resolution, r.repetitions
        );
    }
}
