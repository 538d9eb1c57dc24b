//! `bench --suite` writes one self-describing report; `bench --compare` puts reports side by
//! side (a markdown table and a chart) and refuses reports of another suite, naming the
//! difference.

use super::*;

#[test]
fn the_suite_reports_and_two_reports_compare_and_other_suites_are_refused() {
    let Some(ctx) = gpu() else { return };
    drop(ctx);
    let dir = tmp("suite");
    let a = dir.join("a.json");
    let out = run_ok(&[
        "bench",
        "--suite",
        "--repeats",
        "1",
        "--json",
        a.to_str().expect("utf8"),
    ]);
    let report: nerfpp::job::suite::Report =
        serde_json::from_str(&std::fs::read_to_string(&a).expect("the report")).expect("a report");
    assert_eq!(report.suite, nerfpp::job::suite::SUITE);
    assert_eq!(report.cases, nerfpp::job::suite::cases());
    assert_eq!(report.repeats, 1);
    assert!(!report.machine.driver.is_empty() && report.machine.alu_peak_gflops > 0.0);
    assert_eq!(report.nerfpp.version, env!("CARGO_PKG_VERSION"));
    for (c, r) in report.cases.iter().zip(&report.results) {
        assert_eq!(c.name, r.name);
        assert!(
            r.rays_per_second > 0.0 && r.seconds_per_frame > 0.0,
            "{r:?}"
        );
        if c.mode == "fast" {
            // The fast mode's render of the timed rays against the exact one: the budget held.
            let p = r.psnr_to_exact.expect("a fast case's error");
            assert!(p >= 40.0, "{}: {p} dB to exact", c.name);
        } else {
            let share = r
                .share_of_peak
                .expect("an exact case's share of the ceiling");
            assert!(share > 0.0 && share < 2.0, "{}: {share}", c.name);
        }
    }
    assert!(
        out.contains("| a | ") && out.contains("| tiny fast |"),
        "{out}"
    );

    // A second machine's report (here: the same, twice as fast) side by side.
    let mut twice = report.clone();
    for r in &mut twice.results {
        r.rays_per_second *= 2.0;
    }
    let b = dir.join("b.json");
    std::fs::write(&b, serde_json::to_string(&twice).expect("json")).expect("write");
    let chart = dir.join("compare.png");
    let out = run_ok(&[
        "bench",
        "--compare",
        a.to_str().expect("utf8"),
        b.to_str().expect("utf8"),
        "--chart",
        chart.to_str().expect("utf8"),
    ]);
    let rows: Vec<&str> = out.lines().filter(|l| l.starts_with("| b |")).collect();
    assert_eq!(rows.len(), 4, "{out}");
    assert!(rows.iter().all(|r| r.contains("| 2.00x |")), "{out}");
    let img = image::open(&chart).expect("the chart");
    assert_eq!((img.width(), img.height()), (1100, 700));

    // Another suite: a case with other rays, and a file that is no report.
    let mut other = twice;
    other.cases[3].rays *= 2;
    let c = dir.join("c.json");
    std::fs::write(&c, serde_json::to_string(&other).expect("json")).expect("write");
    let err = run_err(&[
        "bench",
        "--compare",
        a.to_str().expect("utf8"),
        c.to_str().expect("utf8"),
    ]);
    assert!(
        err.contains("c.json: its case `paper fast` has rays 512 where") && err.contains("a.json"),
        "{err}"
    );
    let err = run_err(&["bench", "--compare", a.to_str().expect("utf8"), "/dev/null"]);
    assert!(err.contains("/dev/null"), "{err}");
}
