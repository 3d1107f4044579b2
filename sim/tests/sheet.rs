//! `sim sheet` writes a PNG a person can look at: both cameras, one row per sampled step.

use std::process::Command;

#[test]
fn contact_sheet_is_a_png_of_both_cameras() {
    let dir = std::env::temp_dir().join(format!("sim-sheet-{}", std::process::id()));
    let out = dir.join("sheet.png");
    let status = Command::new(env!("CARGO_BIN_EXE_sim"))
        .args([
            "sheet",
            "--task",
            "lift_cube",
            "--seed",
            "1",
            "--size",
            "84",
            "--every",
            "10",
        ])
        .arg("--out")
        .arg(&out)
        .status()
        .expect("sim runs");
    assert!(status.success());
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&out).unwrap()));
    let reader = decoder.read_info().expect("a PNG");
    let info = reader.info();
    // Two columns of 84 px tiles with 4 px gaps.
    assert_eq!(info.width, 2 * (84 + 4) + 4);
    assert!(info.height >= 2 * (84 + 4) + 4, "at least two rows");
    std::fs::remove_dir_all(&dir).ok();
}
