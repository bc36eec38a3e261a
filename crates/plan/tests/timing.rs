//! Release-build timings (ignored by default; they check nothing but that the benchmarks run):
//! `cargo test -p tarmac-plan --release --test timing -- --ignored --nocapture`.

#[test]
#[ignore = "timing run; use --release -- --ignored --nocapture"]
fn print_timings() {
    for r in tarmac_plan::bench::run(None).unwrap() {
        let cpu = r.cpu_value.map_or("n/a".to_owned(), |c| format!("{c:.3}"));
        println!(
            "{} wall {:.3} {u}, cpu {cpu} {u} (grad evals {}, T {}, {:?}, reps {}, threads 1)",
            r.name,
            r.value,
            r.gradient_evaluations,
            r.horizon,
            r.resolution,
            r.repetitions,
            u = r.unit,
        );
    }
}
