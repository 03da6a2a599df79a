//! `lgp import-rai`: a rai scene becomes a scenario file that loads; unsupported input exits 1
//! with one line naming the file and line; usage errors exit 2.

mod common;

use common::{lgp, root, stderr};
use std::path::PathBuf;

use reach_core::Workspace;

fn real(rel: &str) -> Option<PathBuf> {
    let path = root().join("../shared/scenes/real").join(rel);
    if path.is_file() {
        Some(path)
    } else {
        assert!(
            std::env::var_os("RLGP_REQUIRE_SHARED").is_none(),
            "{} is missing and RLGP_REQUIRE_SHARED is set",
            path.display()
        );
        eprintln!("note: {} does not exist; skipped", path.display());
        None
    }
}

#[test]
fn imports_a_real_scene_to_a_loadable_scenario() {
    let Some(file) = real("rhh-lgp-topic-hsr/tables_with_walls.g") else {
        return;
    };
    let dir = tempfile::tempdir().expect("tmp");
    let out_path = dir.path().join("nested/x.toml");
    let robot = root().join("robots/pr2");
    let out = lgp(&[
        "import-rai",
        file.to_str().expect("utf-8"),
        "--out",
        out_path.to_str().expect("utf-8"),
        "--robot",
        robot.to_str().expect("utf-8"),
        "--domain",
        "domains/pick_place.pddl",
        "--goal",
        "(on a tray)",
    ]);
    assert!(out.status.success(), "stderr: {}", stderr(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(stdout.lines().count(), 1, "{stdout}");
    assert!(
        stdout.contains("5 frames ->")
            && stdout.contains("3 boxes")
            && stdout.contains("1 tray")
            && stdout.contains(out_path.to_str().expect("utf-8")),
        "{stdout}"
    );
    let ws = Workspace::load(&out_path).expect("the written scenario loads");
    assert_eq!(ws.scene().name, "tables_with_walls");
    assert_eq!(ws.scene().trays[0].on.as_deref(), Some("table2"));
    let text = std::fs::read_to_string(&out_path).expect("written");
    assert!(
        text.contains("[task]") && text.contains("(on a tray)"),
        "{text}"
    );
}

#[test]
fn prints_to_stdout_with_out_dash() {
    let dir = tempfile::tempdir().expect("tmp");
    let file = dir.path().join("one.g");
    std::fs::write(
        &file,
        "Frame table1 { shape:ssBox, X=<T t(2 0 .6)>, size=[1 1 .1 .02], contact }\n",
    )
    .expect("write");
    let out = lgp(&[
        "import-rai",
        file.to_str().expect("utf-8"),
        "--out",
        "-",
        "--name",
        "single",
    ]);
    assert!(out.status.success(), "stderr: {}", stderr(&out));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("name = \"single\"") && text.contains("[[box]]"),
        "{text}"
    );
    assert!(stderr(&out).contains("1 box"), "{}", stderr(&out));
}

#[test]
fn unsupported_line_exits_1_naming_the_line() {
    let dir = tempfile::tempdir().expect("tmp");
    let file = dir.path().join("bad.g");
    std::fs::write(
        &file,
        "# a scene with a mesh\nFrame table1 { shape:ssBox, X=<T t(2 0 .6)>, size=[1 1 .1 .02] }\n\
         Frame cup (table1) { shape:mesh, mesh='cup.stl' }\n",
    )
    .expect("write");
    let out_path = dir.path().join("x.toml");
    let out = lgp(&[
        "import-rai",
        file.to_str().expect("utf-8"),
        "--out",
        out_path.to_str().expect("utf-8"),
    ]);
    assert_eq!(out.status.code(), Some(1), "stderr: {}", stderr(&out));
    let err = stderr(&out);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.starts_with("error: ") && err.contains("bad.g:3:") && err.contains("mesh"),
        "{err}"
    );
    assert!(!out_path.exists(), "nothing is written on error");
}

#[test]
fn domain_files_and_missing_files_exit_1() {
    let dir = tempfile::tempdir().expect("tmp");
    let file = dir.path().join("fol.g");
    std::fs::write(&file, "QUIT\nWAIT\n\nFOL_World{\n  hasWait=false\n}\n").expect("write");
    let out = lgp(&["import-rai", file.to_str().expect("utf-8"), "--out", "-"]);
    assert_eq!(out.status.code(), Some(1));
    let err = stderr(&out);
    assert!(
        err.contains("fol.g:4:") && err.contains("FOL domain"),
        "{err}"
    );
    let out = lgp(&["import-rai", "/nonexistent/scene.g", "--out", "-"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("/nonexistent/scene.g"));
}

#[test]
fn domain_without_goal_is_a_usage_error() {
    let out = lgp(&[
        "import-rai",
        "x.g",
        "--out",
        "-",
        "--domain",
        "domains/pick_place.pddl",
    ]);
    assert_eq!(out.status.code(), Some(1), "stderr: {}", stderr(&out));
    assert_eq!(stderr(&out).trim().lines().count(), 1, "{}", stderr(&out));
    let out = lgp(&["import-rai", "x.g"]);
    assert_eq!(out.status.code(), Some(1), "--out is required");
    assert!(stderr(&out).contains("--out"), "{}", stderr(&out));
}

#[test]
fn quiet_drops_the_progress_line_and_keeps_the_output() {
    let Some(file) = real("rhh-lgp-topic-hsr/tables_with_walls.g") else {
        return;
    };
    let file = file.to_str().expect("utf-8");
    let plain = lgp(&["import-rai", file, "--out", "-"]);
    let quiet = lgp(&["-q", "import-rai", file, "--out", "-"]);
    assert!(plain.status.success() && quiet.status.success());
    assert!(stderr(&plain).contains("imported "), "{}", stderr(&plain));
    assert!(!stderr(&quiet).contains("imported "), "{}", stderr(&quiet));
    assert_eq!(plain.stdout, quiet.stdout, "the scenario is the same");
    // -q and -v together are a usage error: one line, exit 1.
    let both = lgp(&["-q", "-v", "import-rai", file, "--out", "-"]);
    assert_eq!(both.status.code(), Some(1));
    assert_eq!(stderr(&both).lines().count(), 1, "{}", stderr(&both));
}
