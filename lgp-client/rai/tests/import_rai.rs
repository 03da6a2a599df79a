//! `lgp_rai`: every rai scene file in the shared rhh-lgp folder imports to a scenario that our
//! scene and workspace loaders accept, with the world boxes computed in scenes/FACTS.md. The
//! boxes are checked on the loaded scene (world-frame bounding boxes of its bodies), not on the
//! text.

use std::path::{Path, PathBuf};

use lgp_rai::{ImportOptions, Imported, RaiError, import_file};
use reach_core::Workspace;
use robots::Scene;
use robots::scene::{BodyKind, StaticBody};

const TOL: f64 = 1e-3;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The shared folder of rai files, beside the repository; `None` (with a note) when absent, a
/// failed test when `RLGP_REQUIRE_SHARED` is set (as CI does).
fn real() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/scenes/real");
    if dir.is_dir() {
        Some(dir)
    } else {
        assert!(
            std::env::var_os("RLGP_REQUIRE_SHARED").is_none(),
            "{} is missing and RLGP_REQUIRE_SHARED is set",
            dir.display()
        );
        eprintln!(
            "note: {} does not exist; the rai import tests over it are skipped",
            dir.display()
        );
        None
    }
}

/// FOL domain files share the folder with the scenes; they are not scenes.
fn is_domain(path: &Path) -> bool {
    path.file_name()
        .is_some_and(|n| n.to_string_lossy().starts_with("fol-"))
}

/// Every `.g` file under `dir`, sorted.
fn g_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).expect("readable folder") {
            let path = entry.expect("entry").path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|e| e == "g") {
                out.push(path);
            }
        }
    }
    out.sort();
    out
}

fn import(path: &Path) -> Imported {
    let name = path
        .file_stem()
        .expect("stem")
        .to_string_lossy()
        .into_owned();
    import_file(path, &ImportOptions::new(name))
        .unwrap_or_else(|e| panic!("{} does not import: {e}", path.display()))
}

/// The scene part of a scenario text, loaded as a scene file.
fn load_scene(text: &str, origin: &str) -> Scene {
    let mut table: toml::Table = toml::from_str(text).expect("valid TOML");
    for key in ["robot", "graph", "task"] {
        table.remove(key);
    }
    let scene_text = toml::to_string(&table).expect("serialises");
    Scene::from_toml_str(&scene_text, origin).unwrap_or_else(|e| panic!("{origin}: {e}"))
}

/// World-frame bounding box `[[x0, x1], [y0, y1], [z0, z1]]` of a body.
fn aabb(body: &StaticBody) -> [[f64; 2]; 3] {
    let (centre, half) = body.shape.local_aabb();
    let c = body.world_from_body * centre;
    let extent = body
        .world_from_body
        .rotation
        .to_rotation_matrix()
        .matrix()
        .abs()
        * half;
    [0, 1, 2].map(|i| [c[i] - extent[i], c[i] + extent[i]])
}

fn static_box(scene: &Scene, name: &str) -> [[f64; 2]; 3] {
    let body = scene
        .static_bodies()
        .into_iter()
        .find(|b| b.name == name)
        .unwrap_or_else(|| panic!("no static body '{name}' in scene {}", scene.name));
    aabb(&body)
}

fn kind(scene: &Scene, name: &str) -> BodyKind {
    scene
        .bodies
        .iter()
        .find(|b| b.name == name)
        .unwrap_or_else(|| panic!("no body '{name}'"))
        .kind
}

fn assert_range(actual: [f64; 2], expected: [f64; 2], what: &str) {
    assert!(
        (actual[0] - expected[0]).abs() < TOL && (actual[1] - expected[1]).abs() < TOL,
        "{what}: {actual:?}, expected {expected:?}"
    );
}

fn scene_at(dir: &Path, rel: &str) -> Scene {
    import(&dir.join(rel)).scene
}

#[test]
fn every_scene_file_imports_and_loads() {
    let Some(dir) = real() else { return };
    let files = g_files(&dir);
    assert!(files.len() >= 10, "{files:?}");
    let scenarios = repo().join("scenarios");
    for path in files.iter().filter(|p| !is_domain(p)) {
        let imported = import(path);
        let origin = path.display().to_string();
        // The written text loads as a scene, and gives the scene the import returned.
        assert_eq!(
            load_scene(&imported.scenario, &origin),
            imported.scene,
            "{origin}"
        );
        // And as a workspace, with the robot path read relative to a file in scenarios/.
        let ws = Workspace::from_toml_str(&imported.scenario, &scenarios, &origin)
            .unwrap_or_else(|e| panic!("{origin}: {e}"));
        assert_eq!(ws.params().n_nodes, 200, "{origin}");
        let (lo, hi) = (ws.params().bounds_min, ws.params().bounds_max);
        assert!((0..3).all(|i| lo[i] < hi[i]), "{origin}: {lo:?} {hi:?}");
        // Every table and tray top lies inside the graph's box in x and y.
        for body in imported.scene.static_bodies() {
            let is_support = imported.scene.support_top(&body.name).is_some();
            if is_support {
                let b = aabb(&body);
                assert!(
                    lo[0] <= b[0][0] && b[0][1] <= hi[0] && lo[1] <= b[1][0] && b[1][1] <= hi[1],
                    "{origin}: {} {b:?} outside {lo:?}..{hi:?}",
                    body.name
                );
            }
        }
        assert_eq!(
            imported.summary.frames,
            imported.scene.bodies.len()
                + imported.scene.trays.len()
                + imported.scene.objects.len()
                + 2 * imported.scene.cabinets.len()
                + imported
                    .notes
                    .iter()
                    .filter(|n| n.contains("merged into tray"))
                    .count(),
            "{origin}: every frame is written or merged"
        );
    }
}

#[test]
fn domain_files_are_refused() {
    let Some(dir) = real() else { return };
    let domains: Vec<PathBuf> = g_files(&dir).into_iter().filter(|p| is_domain(p)).collect();
    assert!(!domains.is_empty());
    for path in domains {
        let err = import_file(&path, &ImportOptions::new("x")).expect_err("a domain");
        assert!(matches!(err, RaiError::NotAScene { .. }), "{err}");
        assert!(err.to_string().contains("FOL domain"), "{err}");
    }
}

#[test]
fn tables_with_walls() {
    let Some(dir) = real() else { return };
    for rel in [
        "rhh-lgp-topic-hsr/tables_with_walls.g",
        "rhh-lgp-drawer_experiments/tables_with_walls.g",
    ] {
        let scene = scene_at(&dir, rel);
        let t1 = static_box(&scene, "table1");
        assert_range(t1[0], [1.7, 2.7], "table1 x");
        assert_range(t1[1], [0.3, 2.2], "table1 y");
        assert_range(t1[2], [0.55, 0.65], "table1 z");
        let t2 = static_box(&scene, "table2");
        assert_range(t2[0], [1.7, 2.7], "table2 x");
        assert_range(t2[1], [-2.2, -0.3], "table2 y");
        assert_eq!(kind(&scene, "table1"), BodyKind::Table);
        assert_eq!(kind(&scene, "table2"), BodyKind::Table);
        // One tray (the 0.15 m tray and its 0.27 m plate) on table2.
        assert_eq!(scene.trays.len(), 1, "{rel}");
        let tray = &scene.trays[0];
        assert_eq!(tray.name, "tray");
        assert_eq!(tray.on.as_deref(), Some("table2"));
        let c = tray.world_from_tray.translation.vector;
        assert!((c.x - 2.2).abs() < TOL && (c.y + 1.25).abs() < TOL, "{c}");
        assert!((tray.top() - 0.69).abs() < TOL, "{}", tray.top());
        assert!((tray.size.x - 0.27).abs() < TOL && (tray.size.y - 0.27).abs() < TOL);
        let wall = static_box(&scene, "wall");
        assert_range(wall[0], [1.1, 2.7], "wall x");
        assert_range(wall[1], [-0.15, 0.15], "wall y");
        assert_range(wall[2], [0.0, 1.0], "wall z");
        assert_eq!(kind(&scene, "wall"), BodyKind::Wall);
        assert_eq!(scene.bodies.len(), 3, "no perimeter walls");
        assert!(scene.objects.is_empty());
    }
}

#[test]
fn room() {
    let Some(dir) = real() else { return };
    let scene = scene_at(&dir, "rhh-lgp-topic-hsr/room.g");
    for (name, y) in [("table1", [-0.7, 1.2]), ("table2", [-3.2, -1.3])] {
        let t = static_box(&scene, name);
        assert_range(t[0], [1.95, 2.45], &format!("{name} x"));
        assert_range(t[1], y, &format!("{name} y"));
        assert!((t[2][1] - 0.65).abs() < TOL);
    }
    let tray = &scene.trays[0];
    let c = tray.world_from_tray.translation.vector;
    assert!((c.x - 2.2).abs() < TOL && (c.y + 2.25).abs() < TOL && (tray.top() - 0.69).abs() < TOL);
    let divider = static_box(&scene, "wall");
    assert_range(divider[0], [1.05, 2.55], "divider x");
    assert_range(divider[1], [-1.035, -0.965], "divider y");
    assert_range(divider[2], [0.0, 1.0], "divider z");
    // The four perimeter walls `_1`..`_4`, renamed, bound the room's interior.
    let perimeter: Vec<_> = scene
        .bodies
        .iter()
        .filter(|b| b.kind == BodyKind::Wall && b.name != "wall")
        .map(|b| b.name.as_str())
        .collect();
    assert_eq!(perimeter, ["wall_1", "wall_2", "wall_3", "wall_4"]);
    let boxes: Vec<[[f64; 2]; 3]> = perimeter.iter().map(|n| static_box(&scene, n)).collect();
    // Inner faces: the walls' faces that look at the room's centre.
    let centre = [0.35, -1.0];
    let mut interior = [[f64::NEG_INFINITY, f64::INFINITY]; 2];
    for b in &boxes {
        let thin = if b[0][1] - b[0][0] < b[1][1] - b[1][0] {
            0
        } else {
            1
        };
        if b[thin][0] > centre[thin] {
            interior[thin][1] = interior[thin][1].min(b[thin][0]);
        } else {
            interior[thin][0] = interior[thin][0].max(b[thin][1]);
        }
        assert_range(b[2], [0.0, 1.0], "perimeter wall z");
    }
    assert_range(interior[0], [-1.975, 2.675], "room interior x");
    assert_range(interior[1], [-3.475, 1.475], "room interior y");
}

#[test]
fn tables2_yawed_tables() {
    let Some(dir) = real() else { return };
    for rel in [
        "rhh-lgp-drawer_experiments/tables2.g",
        "rhh-lgp-mattia_internship/tables2.g",
    ] {
        let scene = scene_at(&dir, rel);
        let t1 = static_box(&scene, "table1");
        assert_range(t1[0], [-1.1, 1.1], "table1 x");
        assert_range(t1[1], [1.6, 2.4], "table1 y");
        let t2 = static_box(&scene, "table2");
        assert_range(t2[0], [1.6, 2.4], "table2 x");
        assert_range(t2[1], [-1.1, 1.1], "table2 y");
        for b in &scene.bodies {
            assert_eq!(b.kind, BodyKind::Table, "{rel}: {}", b.name);
            assert!((b.top() - 0.65).abs() < TOL);
        }
    }
    let scene = scene_at(&dir, "rhh-lgp-mattia_internship/tables2.g");
    let t3 = static_box(&scene, "table3");
    assert_range(t3[0], [-1.1, 1.1], "table3 x");
    assert_range(t3[1], [-2.4, -1.6], "table3 y");
}

#[test]
fn drawer() {
    let Some(dir) = real() else { return };
    let scene = scene_at(&dir, "rhh-lgp-drawer_experiments/drawer.g");
    // `rame table0` is the frame table0.
    let t0 = static_box(&scene, "table0");
    assert_range(t0[0], [-0.199, 1.801], "table0 x");
    assert_range(t0[1], [-0.6, -0.1], "table0 y");
    assert_range(t0[2], [0.69, 0.79], "table0 z");
    assert_eq!(kind(&scene, "table0"), BodyKind::Table);
    // The knob and its drawer: a cabinet whose drawer opens 0.5 m along the knob's +y.
    assert_eq!(scene.cabinets.len(), 1);
    let drawer = &scene.cabinets[0].drawer;
    assert_eq!(drawer.name, "drawer");
    assert_eq!(drawer.knob.name, "knob");
    let bodies = scene.drawer_bodies(drawer, 0.0);
    let d = aabb(&bodies[0]);
    assert_range(d[0], [0.551, 1.051], "drawer x");
    assert_range(d[1], [-0.63, -0.13], "drawer y");
    assert_range(d[2], [0.40, 0.50], "drawer z");
    let knob = drawer.world_from_knob(0.0).translation.vector;
    assert!(
        (knob - nalgebra::Vector3::new(0.800721, -0.1, 0.45)).norm() < TOL,
        "{knob}"
    );
    assert!((drawer.axis.into_inner() - nalgebra::Vector3::y()).norm() < 1e-9);
    assert!((drawer.travel - 0.5).abs() < 1e-12);
    let open = drawer.world_from_knob(drawer.travel).translation.vector;
    assert!((open - knob - nalgebra::Vector3::new(0.0, 0.5, 0.0)).norm() < 1e-9);
    // The two cubes float 2 cm above table0 in rai; they are written resting on it.
    let centres: Vec<(&str, f64, f64)> = scene
        .objects
        .iter()
        .map(|o| {
            let c = o.world_from_object.translation.vector;
            (o.name.as_str(), c.x, c.y)
        })
        .collect();
    assert_eq!(centres.len(), 2);
    for ((name, x, y), (want_name, wx, wy)) in centres
        .iter()
        .zip([("cilinder", 0.55, -0.2), ("cilinder2", 0.35, -0.2)])
    {
        assert_eq!(*name, want_name);
        assert!(
            (x - wx).abs() < TOL && (y - wy).abs() < TOL,
            "{name}: ({x}, {y})"
        );
    }
    for o in &scene.objects {
        assert_eq!(o.on.as_deref(), Some("table0"));
        assert!((o.world_from_object.translation.vector.z - 0.84).abs() < TOL);
    }
}

#[test]
fn tables_with_walls_original() {
    let Some(dir) = real() else { return };
    let scene = scene_at(&dir, "rhh-lgp-topic-hsr/tables_with_walls_original.g");
    let t1 = static_box(&scene, "table1");
    assert_range(t1[0], [2.0, 3.0], "table1 x");
    assert_range(t1[1], [0.05, 2.45], "table1 y");
    let wall1 = static_box(&scene, "wall1");
    assert_range(wall1[0], [0.79, 0.81], "wall1 x");
    assert_range(wall1[1], [0.05, 0.85], "wall1 y");
    let wall2 = static_box(&scene, "wall2");
    assert_range(wall2[0], [0.8, 3.0], "wall2 x");
    assert_range(wall2[1], [-0.01, 0.01], "wall2 y");
    let tray = &scene.trays[0];
    let c = tray.world_from_tray.translation.vector;
    assert!((c.x - 2.5).abs() < TOL && (c.y + 1.25).abs() < TOL && (c.z - 0.67).abs() < TOL);
    // Perimeter `_1`..`_4`: 0.02 thick, z 0.02 .. 0.58, all walls.
    let expected = [
        ("wall_1", [-1.975, 2.975], [-2.51, -2.49]),
        ("wall_2", [-1.975, 2.975], [2.49, 2.51]),
        ("wall_3", [3.09, 3.11], [-2.475, 2.475]),
        ("wall_4", [-2.01, -1.99], [-2.475, 2.475]),
    ];
    for (name, x, y) in expected {
        let b = static_box(&scene, name);
        assert_range(b[0], x, &format!("{name} x"));
        assert_range(b[1], y, &format!("{name} y"));
        assert_range(b[2], [0.02, 0.58], &format!("{name} z"));
        assert_eq!(kind(&scene, name), BodyKind::Wall);
    }
}

#[test]
fn tables3_and_the_shifted_variant() {
    let Some(dir) = real() else { return };
    let scene = scene_at(&dir, "rhh-lgp-topic-hsr/tables3.g");
    let t1 = static_box(&scene, "table1");
    assert_range(t1[0], [-1.2, 1.2], "table1 x");
    assert_range(t1[1], [2.0, 4.0], "table1 y");
    assert_range(t1[2], [0.0, 0.6], "table1 z");
    let t2 = static_box(&scene, "table2");
    assert_range(t2[0], [1.3, 2.7], "table2 x");
    assert_range(t2[1], [-0.2, 1.8], "table2 y");
    let scene = scene_at(
        &dir,
        "rhh-lgp-topic-hsr/tables_with_walls_shifted_to_test.g",
    );
    let c = scene.trays[0].world_from_tray.translation.vector;
    assert!((c.x - 1.5).abs() < TOL && (c.y + 2.0).abs() < TOL && (c.z - 0.67).abs() < TOL);
    assert_eq!(scene.bodies.len(), 2, "the wall is commented out");
}
