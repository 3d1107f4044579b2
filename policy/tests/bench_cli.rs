//! `policy bench` as users start it: the `lite` preset's figures as JSON, the inference path's heap
//! allocations per chunk among them (counted by the binary's allocator; issue 33 asks for none once warm).

use std::process::Command;

/// `policy bench --presets lite --runs 2 --json`, RAYON_NUM_THREADS as given: its stdout.
fn bench(threads: Option<&str>) -> String {
    let mut command = Command::new(env!("CARGO_BIN_EXE_policy"));
    command.args(["bench", "--presets", "lite", "--runs", "2", "--json"]);
    match threads {
        Some(n) => command.env("RAYON_NUM_THREADS", n),
        None => command.env_remove("RAYON_NUM_THREADS"),
    };
    let out = command.output().expect("policy bench runs");
    assert!(
        out.status.success(),
        "policy bench failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

fn last_json(stdout: &str) -> serde_json::Value {
    serde_json::from_str(stdout.lines().last().expect("a JSON line")).unwrap()
}

#[test]
fn the_bench_reports_each_precisions_chunk_time_and_its_allocations() {
    let stdout = bench(None);
    assert!(
        stdout.contains("heap allocations per chunk once warm"),
        "the table names the allocations: {stdout}"
    );
    let json = last_json(&stdout);
    let lite = &json["bench"]["lite"];
    let times = lite["cp1_end_to_end"].as_array().unwrap();
    let counted = lite["cp1_end_to_end_allocations"].as_array().unwrap();
    let names = |rows: &[serde_json::Value]| -> Vec<String> {
        rows.iter()
            .map(|r| r[0].as_str().unwrap().to_string())
            .collect()
    };
    assert_eq!(names(times), ["f32", "bf16", "f16"]);
    assert_eq!(names(counted), names(times));
    for row in times {
        assert!(row[1]["median_ms"].as_f64().unwrap() > 0.0, "{row}");
    }
    for row in counted {
        // Counted, not null: the binary's global allocator is the counting one. (Today every candle
        // operation allocates its output, about 4,300 allocations per `lite` chunk; when the inference path
        // gets its workspace, this becomes the place to assert none.)
        let count = row[1]["count"].as_u64();
        let bytes = row[1]["bytes"].as_u64();
        assert!(count.is_some() && bytes.is_some(), "not counted: {row}");
    }
}

#[test]
fn the_thread_count_is_settled_once_so_products_do_not_work_it_out_again() {
    // Unset, candle reads /proc and sysfs for the count on every product: hundreds of allocations per
    // chunk. The binary settles it at start, so a chunk allocates as much as with the variable given.
    let settled = last_json(&bench(None));
    let threads = settled["threads"]
        .as_u64()
        .expect("the count used")
        .to_string();
    let given = last_json(&bench(Some(&threads)));
    let counts = |json: &serde_json::Value| -> Vec<u64> {
        json["bench"]["lite"]["cp1_end_to_end_allocations"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r[1]["count"].as_u64().unwrap())
            .collect()
    };
    assert_eq!(counts(&settled), counts(&given));
}
