//! The MuJoCo bridge: scenes build, both eyes render, segmentation labels the target, and the
//! physics is reproducible from the seed. Needs `./setup` (MuJoCo in .venv).

use experiments::sim::{has_content, Placement, SceneSpec, Simulator};
use opencv::prelude::*;

fn preset(name: &str) -> SceneSpec {
    let path = format!("{}/scenes/{name}.toml", env!("CARGO_MANIFEST_DIR"));
    SceneSpec::from_toml(&std::fs::read_to_string(&path).unwrap(), &path).unwrap()
}

fn simulator(spec: &SceneSpec, seed: u64) -> Simulator {
    Simulator::of_scene(spec, seed, Placement::Training).unwrap()
}

#[test]
fn every_preset_renders_both_eyes_with_the_target_labelled() {
    for name in ["one_object", "three_objects", "five_objects"] {
        let spec = preset(name);
        let sim = simulator(&spec, 1);
        sim.step(50).unwrap();
        for eye in ["left_eye", "right_eye"] {
            let image = sim.rgb(eye).unwrap();
            assert_eq!(
                (image.cols(), image.rows(), image.channels()),
                (160, 120, 3)
            );
            assert!(has_content(&image), "{name} {eye}: a blank frame");
            let labels = sim.labels(eye).unwrap();
            let target = labels
                .data_bytes()
                .unwrap()
                .iter()
                .filter(|&&l| l == spec.target_label())
                .count();
            assert!(
                target > 50,
                "{name} {eye}: the target covers only {target} pixels"
            );
            for k in 1..=spec.object.len() as u8 {
                assert!(
                    labels.data_bytes().unwrap().contains(&k),
                    "{name} {eye}: object {k} not seen"
                );
            }
        }
    }
}

#[test]
fn the_eyes_see_from_two_places_and_leaning_moves_them() {
    let spec = preset("three_objects");
    let sim = simulator(&spec, 2);
    let (left, _, fovy) = sim.camera_pose("left_eye").unwrap();
    let (right, _, _) = sim.camera_pose("right_eye").unwrap();
    let baseline = ((left[0] - right[0]).powi(2)
        + (left[1] - right[1]).powi(2)
        + (left[2] - right[2]).powi(2))
    .sqrt();
    assert!((baseline - spec.view.baseline).abs() < 1e-6, "{baseline}");
    assert_eq!(fovy, spec.view.fovy);
    sim.set_control("lean", spec.view.lean_degrees.to_radians())
        .unwrap();
    sim.step(1000).unwrap();
    let (leaned, _, _) = sim.camera_pose("left_eye").unwrap();
    let moved = ((leaned[0] - left[0]).powi(2) + (leaned[2] - left[2]).powi(2)).sqrt();
    assert!(moved > 0.05, "leaning moved the eye only {moved} m");
}

#[test]
fn the_same_seed_gives_the_same_physics() {
    let spec = preset("five_objects");
    let run = |seed| {
        let sim = simulator(&spec, seed);
        let mut hashes = Vec::new();
        for _ in 0..5 {
            sim.step(100).unwrap();
            hashes.push(sim.state_hash().unwrap());
        }
        hashes
    };
    assert_eq!(run(7), run(7));
    assert_ne!(run(7), run(8), "the seed should move the objects' start");
}

#[test]
fn bad_specs_name_the_field() {
    let base = std::fs::read_to_string(format!(
        "{}/scenes/one_object.toml",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap();
    let error = |text: &str| {
        SceneSpec::from_toml(text, "bad.toml")
            .expect_err("rejected")
            .to_string()
    };

    let e = error(&base.replace("rgba =", "colour = [1.0]\nrgba ="));
    assert!(
        e.contains("bad.toml") && e.contains("unknown field") && e.contains("colour"),
        "{e}"
    );

    let e = error(&base.replace("size = [0.03, 0.045]\n", ""));
    assert!(e.contains("missing field") && e.contains("size"), "{e}");

    let e = error(&base.replace("target = \"mug\"", "target = \"cup\""));
    assert!(e.contains("target `cup` is not in the scene"), "{e}");

    let e = error(&base.replace("size = [0.03, 0.045]", "size = [0.03]"));
    assert!(e.contains("cylinder needs `size` with 2"), "{e}");

    let e = error(&base.replace("shape = \"cylinder\"", "shape = \"torus\""));
    assert!(e.contains("torus"), "{e}");

    let faces = "faces = [[1.0, 0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 1.0], \
                 [1.0, 0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 1.0]]\nrgba =";
    let e = error(&base.replace("rgba =", faces));
    assert!(e.contains("`faces` is for shape = \"box\" only"), "{e}");

    let e = error(&base.replace("rgba =", "speckle = 1.5\nrgba ="));
    assert!(
        e.contains("`mug`: `speckle` is a share in 0..=1") && e.contains("1.5"),
        "{e}"
    );

    let e = error(&format!(
        "{base}\n[validation]\nplacements = 0\nspread = 0.1\n"
    ));
    assert!(
        e.contains("validation: placements must lie in 1..=32"),
        "{e}"
    );

    let e = error(&format!("{base}\n[view]\nshadow_size = 100\n"));
    assert!(
        e.contains("bad.toml")
            && e.contains("view: shadow_size must lie in 256..=8192")
            && e.contains("100"),
        "{e}"
    );
}

#[test]
fn a_smaller_shadow_map_moves_only_the_shadows_edges() {
    // The scene's shadow_size reaches the renderer: the same world at 1024 texels differs
    // from the default 2048 in some pixels, and only in few (the shadows' edges), while the
    // labels (which draw no shadows) are the same.
    let path = format!("{}/scenes/three_objects.toml", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap();
    let coarse =
        SceneSpec::from_toml(&format!("{text}\n[view]\nshadow_size = 1024\n"), &path).unwrap();
    let fine = preset("three_objects");
    assert_eq!(
        (fine.view.shadow_size(), coarse.view.shadow_size()),
        (2048, 1024)
    );
    let frames = |spec: &SceneSpec| {
        let sim = simulator(spec, 1);
        sim.step(50).unwrap();
        let rgb = sim.rgb("left_eye").unwrap();
        let labels = sim.labels("left_eye").unwrap();
        (
            rgb.data_bytes().unwrap().to_vec(),
            labels.data_bytes().unwrap().to_vec(),
        )
    };
    let ((fine_rgb, fine_labels), (coarse_rgb, coarse_labels)) = (frames(&fine), frames(&coarse));
    assert_eq!(fine_labels, coarse_labels);
    let pixels = fine_rgb.len() / 3;
    let differing = fine_rgb
        .chunks(3)
        .zip(coarse_rgb.chunks(3))
        .filter(|(a, b)| a != b)
        .count();
    println!("{differing} of {pixels} pixels differ");
    assert!(
        differing > 0,
        "the shadow map's size did not reach the renderer"
    );
    assert!(
        differing * 100 < pixels * 5,
        "{differing} of {pixels} pixels differ: more than shadows' edges"
    );
}

#[test]
fn household_meshes_from_robosuite_are_each_one_label() {
    // Each object is several geoms once attached (robosuite's mesh body inside ours), yet one
    // label; all four are seen.
    let spec = preset("household");
    let sim = simulator(&spec, 1);
    sim.step(300).unwrap();
    let labels = sim.labels("left_eye").unwrap();
    let bytes = labels.data_bytes().unwrap();
    for (i, o) in spec.object.iter().enumerate() {
        let pixels = bytes.iter().filter(|&&v| v == 1 + i as u8).count();
        println!("{}: {pixels} pixels", o.name);
        assert!(pixels > 30, "{}: {pixels} pixels labelled", o.name);
        // It stands where the spec put it (within the seed's 2 cm jitter and its settling).
        let p = sim.body_pose(&format!("object:{}", o.name)).unwrap();
        let (dx, dy) = (p[0] - o.position[0], p[1] - o.position[1]);
        assert!(
            dx.hypot(dy) < 0.04,
            "{} settled {:.3} m away",
            o.name,
            dx.hypot(dy)
        );
    }
    let bad = "name = \"x\"\ntarget = \"t\"\n[[object]]\nname = \"t\"\nshape = \"mesh\"\nmodel = \"teapot\"\nsize = [0.1, 0.1, 0.1]\nposition = [0.0, 0.0]\n";
    let err = SceneSpec::from_toml(bad, "bad.toml")
        .unwrap_err()
        .to_string();
    assert!(err.contains("teapot") && err.contains("can"), "{err}");
}

#[test]
fn an_object_turned_in_the_spec_is_turned_in_the_world() {
    // Degrees about the vertical of a body standing upright.
    let yaw_of = |sim: &Simulator, body: &str| {
        let q = sim.body_pose(body).unwrap();
        (2.0 * (q[3] * q[6] + q[4] * q[5]))
            .atan2(1.0 - 2.0 * (q[5] * q[5] + q[6] * q[6]))
            .to_degrees()
    };
    // The spec's yaw is degrees; MuJoCo must receive the same turn (±10 degrees of jitter at
    // the block's default 2 cm), not that number read in other units.
    for yaw in [0.0, 90.0, -60.0] {
        let mut spec = preset("sided_block");
        let block = spec.object.iter_mut().find(|o| o.name == "block").unwrap();
        block.yaw = Some(yaw);
        let turned = yaw_of(&simulator(&spec, 3), "object:block");
        let off = (turned - yaw + 540.0).rem_euclid(360.0) - 180.0;
        assert!(
            off.abs() <= 10.5,
            "asked for {yaw}, got {turned:.1} degrees"
        );
    }
    // Touching clutter (3 mm of jitter) turns by 1.5 degrees at most, or its boxes would start
    // inside the mug they touch.
    let spec = preset("clutter_5");
    for seed in 1..=5 {
        let turned = yaw_of(&simulator(&spec, seed), "object:front");
        assert!(
            turned.abs() <= 1.55,
            "seed {seed}: turned {turned:.2} degrees"
        );
    }
}

#[test]
fn a_users_own_mjcf_is_a_scene_and_what_it_lacks_is_named() {
    let dir = tempfile::tempdir().unwrap();
    // The user's model: here the generated one-object scene, saved as a file.
    let generated = preset("one_object").to_mjcf(3);
    // Its assets in a file of their own, included (and nested once more), as users write them.
    let (start, end) = (
        generated.find("  <asset>").unwrap(),
        generated.find("</asset>\n").unwrap() + "</asset>\n".len(),
    );
    let block = &generated[start..end];
    let cut = start + block[..block.len() / 2].rfind('\n').unwrap() + 1;
    let (first, second) = (&generated[start..cut], &generated[cut..end]);
    std::fs::create_dir_all(dir.path().join("parts")).unwrap();
    std::fs::write(
        dir.path().join("parts/assets.xml"),
        format!(
            "<?xml version=\"1.0\"?>\n<mujoco>{first}<include file=\"parts/more.xml\"/></mujoco>"
        ),
    )
    .unwrap();
    std::fs::write(
        dir.path().join("parts/more.xml"),
        format!("<mujoco model=\"more\">{second}</mujoco>"),
    )
    .unwrap();
    std::fs::write(
        dir.path().join("mine.xml"),
        format!(
            "{}<include file=\"parts/assets.xml\" />{}",
            &generated[..start],
            &generated[end..]
        ),
    )
    .unwrap();
    let spec_text = "name = \"mine\"\ntarget = \"mug\"\nmjcf = \"mine.xml\"\n[[object]]\nname = \"mug\"\nshape = \"cylinder\"\nsize = [0.03, 0.045]\nrgba = [0.15, 0.25, 0.85, 1.0]\nposition = [0.0, 0.0]\n";
    let spec_path = dir.path().join("mine.toml");
    let spec = SceneSpec::from_toml(spec_text, spec_path.to_str().unwrap()).unwrap();
    assert_eq!(
        spec.to_mjcf(99),
        generated,
        "the file, its includes expanded, is the model, whatever the seed"
    );
    let sim = simulator(&spec, 0);
    sim.step(50).unwrap();
    let labels = sim.labels("left_eye").unwrap();
    assert!(
        labels.data_bytes().unwrap().contains(&1),
        "the mug is labelled"
    );
    // Its objects start where the file puts them, so they cannot be placed anew for validation.
    let err = SceneSpec::from_toml(
        &format!("{spec_text}[validation]\nplacements = 2\nspread = 0.1\n"),
        spec_path.to_str().unwrap(),
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("cannot be placed anew"), "{err}");
    std::fs::write(
        dir.path().join("mine.xml"),
        generated.replace("name=\"left_eye\"", "name=\"eye\""),
    )
    .unwrap();
    let err = SceneSpec::from_toml(spec_text, spec_path.to_str().unwrap())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("left_eye") && err.contains("mine.xml"),
        "{err}"
    );
    // An include that is not there, and one that includes itself, are named.
    for (body, says) in [
        (
            "<include file=\"gone.xml\"/>",
            "include `gone.xml`: cannot read",
        ),
        ("<include file=\"mine.xml\"/>", "nest deeper than"),
    ] {
        std::fs::write(
            dir.path().join("mine.xml"),
            generated.replace("<worldbody>", &format!("{body}<worldbody>")),
        )
        .unwrap();
        let err = SceneSpec::from_toml(spec_text, spec_path.to_str().unwrap())
            .unwrap_err()
            .to_string();
        assert!(err.contains(says) && err.contains("mine.xml"), "{err}");
    }
}

#[test]
fn a_frame_keeps_its_depth_in_millimetres_and_sees_the_objects_where_they_are() {
    use experiments::data::collect::run_episode;
    use experiments::data::frame::depth_millimetres;
    use experiments::data::repertoire::Repertoire;
    // The conversion: whole millimetres; nothing at the far plane, past 65 m, or not a depth.
    let mm = depth_millimetres(&[0.5004, 1.2346, 5.0, f32::NAN, 0.0, 0.0001], 3, 2).unwrap();
    assert_eq!(mm.data_typed::<u16>().unwrap(), [500, 1235, 0, 0, 0, 0]);
    let err = depth_millimetres(&[0.5; 5], 3, 2).unwrap_err().to_string();
    assert!(err.contains("5 values is not 3x2"), "{err}");
    // A captured frame's depth puts the target's pixels where the target is.
    let spec = preset("one_object");
    let names = ["static".to_string()];
    let episode = run_episode(&spec, &Repertoire::builtin(), &names, 1, None, |_| {}).unwrap();
    for frame in &episode.frames {
        let view = frame.view().unwrap().expect("a captured frame has depth");
        let centre = frame.info.object_position(&spec.target).unwrap();
        let cloud = view.cloud(1);
        let on_target: Vec<_> = cloud
            .points
            .iter()
            .zip(view.labels_at(&cloud).unwrap())
            .filter(|(_, l)| *l == spec.target_label())
            .map(|(p, _)| p)
            .collect();
        assert!(on_target.len() > 50, "{}", frame.info.name);
        let half = spec
            .half_width(&spec.target)
            .max(spec.half_height(&spec.target));
        let far = on_target
            .iter()
            .filter(|p| (**p - centre).norm() > half * 1.8 + 0.005)
            .count();
        assert!(
            far * 50 < on_target.len(),
            "{}: {far} of the target's {} points lie off it",
            frame.info.name,
            on_target.len()
        );
    }
    // A depth of another size than its image (a damaged record) is refused by name.
    let frame = &episode.frames[0];
    let damaged = experiments::data::frame::Frame {
        info: frame.info.clone(),
        image: frame.image.try_clone().unwrap(),
        labels: frame.labels.try_clone().unwrap(),
        depth: Some(depth_millimetres(&[0.5; 6], 3, 2).unwrap()),
        own_body: None,
    };
    let err = match damaged.view() {
        Err(e) => e.to_string(),
        Ok(_) => panic!("a 3x2 depth of a 160x120 image was read"),
    };
    assert!(
        err.contains(&frame.info.name) && err.contains("depth is 3x2 but its image 160x120"),
        "{err}"
    );
}

#[test]
fn both_eyes_rendered_side_by_side_are_what_each_renders_alone() {
    // The second eye is rendered on a renderer of its own, on another thread: the images must
    // be the ones the simulator's own renderer makes, bit for bit, colour, depth and labels,
    // and stay so after the physics moves on (the helper reads the current state).
    let mut spec = preset("sided_block");
    spec.view.width = 96;
    spec.view.height = 72;
    let sim = simulator(&spec, 3);
    for round in 0..2 {
        sim.step(40).unwrap();
        let cameras = ["left_eye", "right_eye", "left_eye"];
        let together = sim.images(&cameras).unwrap();
        assert_eq!(together.len(), 3);
        for (seen, camera) in together.iter().zip(cameras) {
            let alone = sim.rgb(camera).unwrap();
            assert_eq!(
                seen.image.data_bytes().unwrap(),
                alone.data_bytes().unwrap(),
                "round {round}, {camera}: colour"
            );
            assert_eq!(seen.depth, sim.depth(camera).unwrap(), "{camera}: depth");
            assert_eq!(
                seen.labels.data_bytes().unwrap(),
                sim.labels(camera).unwrap().data_bytes().unwrap(),
                "{camera}: labels"
            );
        }
        assert_ne!(
            together[0].image.data_bytes().unwrap(),
            together[1].image.data_bytes().unwrap(),
            "the eyes see from two places"
        );
    }
}

#[test]
fn renderers_on_the_kept_gl_contexts_draw_what_a_renderer_of_its_own_draws() {
    // Every simulator draws on the process's two kept GL contexts (bridge.py's RenderThread),
    // not on a context of its own as mujoco.Renderer does. Its colour, depth and labels must be
    // what mujoco.Renderer makes of the same state, bit for bit, although another scene's
    // renderers draw on the same contexts between its frames.
    use pyo3::prelude::*;
    use pyo3::types::PyBytes;
    let mut scenes = vec![preset("sided_block"), preset("three_objects")];
    for spec in &mut scenes {
        spec.view.width = 96;
        spec.view.height = 72;
    }
    // Starts the interpreter and loads the bridge (as `evovis_bridge`).
    drop(simulator(&scenes[1], 1));
    let script = c"
import evovis_bridge as bridge, mujoco
def frames(scenes, cameras):
    sims = [bridge.Sim(xml, w, h, labelled, home, {}) for xml, w, h, labelled, home in scenes]
    ours, theirs = [], []
    for round in range(2):
        for sim in sims:
            sim.step(40)
        for sim in sims:
            for k, one in enumerate(sim.images(cameras)):
                ours += [(f'{id(sim)} round {round} {cameras[k]} {what}', b) for what, b in zip(('colour', 'depth', 'labels'), one)]
        for sim in sims:
            own = mujoco.Renderer(sim.model, sim.renderer.height, sim.renderer.width)
            for c in cameras:
                theirs += bridge.render_all(own, sim.data, c, sim.geom_label)
            own.close()
    for sim in sims:
        sim.close()
    return ours, theirs
";
    Python::attach(|py| {
        let module = PyModule::from_code(py, script, c"kept_contexts.py", c"kept_contexts")?;
        let args: Vec<_> = scenes
            .iter()
            .map(|s| {
                (
                    s.to_mjcf_placed(2, Placement::Training),
                    s.view.width,
                    s.view.height,
                    s.labelled_bodies(),
                    s.robot_home().map(|h| h.to_vec()),
                )
            })
            .collect();
        let (ours, theirs): (Vec<(String, Py<PyBytes>)>, Vec<Py<PyBytes>>) = module
            .getattr("frames")?
            .call1((args, vec!["left_eye", "right_eye"]))?
            .extract()?;
        assert_eq!(ours.len(), 2 * 2 * 2 * 3);
        assert_eq!(ours.len(), theirs.len());
        for ((what, a), b) in ours.iter().zip(&theirs) {
            assert!(
                a.as_bytes(py) == b.as_bytes(py),
                "{what}: differs from mujoco.Renderer's"
            );
        }
        // Not trivially equal: the two scenes' first colour frames differ.
        assert_ne!(ours[0].1.as_bytes(py), ours[6].1.as_bytes(py));
        PyResult::Ok(())
    })
    .unwrap();
}
