//! `/tactile/hand_map` (sensor_msgs/Image, rgb8) from the daemon, with the saliency panel,
//! read back over DDS by `tactile echo` while a demo bag is replayed, inside a private
//! network namespace (see netns/mod.rs).

mod common;
mod netns;

use common::repo_root;
use netns::{random_models, run_isolated};
use serde_json::Value;
use tactile_layout::Layout;
use tactile_viz::colour::blue_to_red;
use tactile_viz::hand::BACKGROUND;
use tactile_viz::{HandPicture, Image};

#[test]
fn the_daemon_publishes_the_hand_map_with_saliency() {
    let dir = tempfile::tempdir().unwrap();
    let (obj, props) = random_models(dir.path());
    let bag = repo_root().join("models/demo/bowl_00");
    let script = format!(
        r#"
timeout 120 "$TACTILE" run $TACTILE_IF --object-model {obj} --properties-model {props} --ros-args -p hand_map_rate_hz:=2.0 -p hand_map_saliency:=true 2> run.err &
rp=$!
timeout 90 "$TACTILE" echo $TACTILE_IF /tactile/hand_map --json --count 2 --timeout 80 > hand_map.jsonl &
hp=$!
sleep 3
timeout 90 "$TACTILE" replay $TACTILE_IF {bag} --wait-for-subscribers 2 --wait-timeout 60
wait $hp
kill -TERM $rp
wait $rp
cat run.err >&2
"#,
        obj = obj.display(),
        props = props.display(),
        bag = bag.display()
    );
    let (ok, out, err) = run_isolated(&script, dir.path());
    assert!(ok, "script failed:\n{err}\n{out}");
    let text = std::fs::read_to_string(dir.path().join("hand_map.jsonl")).unwrap();
    let msgs: Vec<Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(msgs.len(), 2);
    let layout = Layout::default_layout().unwrap();
    let pic = HandPicture::with_cell(&layout, 16);
    let (w, h) = pic.size(true);
    let mut stamps = Vec::new();
    for m in &msgs {
        assert_eq!(m["encoding"], "rgb8");
        assert_eq!(m["is_bigendian"], 0);
        let width = m["width"].as_u64().unwrap() as u32;
        let height = m["height"].as_u64().unwrap() as u32;
        // Forces and Grad-CAM++ side by side.
        assert_eq!((width, height), (2 * w + 6, h));
        assert_eq!(m["step"].as_u64().unwrap() as u32, 3 * width);
        let data: Vec<u8> = m["data"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap() as u8)
            .collect();
        assert_eq!(data.len(), (3 * width * height) as usize);
        let im = Image {
            width,
            height,
            data,
        };
        for p in layout.patches() {
            for &cell in &p.taxel_cells {
                let (x, y) = pic.cell_centre(cell / 16, cell % 16);
                let force = im.pixel(x, y).unwrap();
                assert_ne!(force, BACKGROUND, "force taxel {cell} not drawn");
                let cam = im.pixel(w + 6 + x, y).unwrap();
                assert!(
                    (0..=1000).any(|k| {
                        let c = blue_to_red(k as f32 / 1000.0);
                        (0..3).all(|i| (c[i] as i16 - cam[i] as i16).abs() <= 2)
                    }),
                    "saliency taxel {cell} is {cam:?}"
                );
            }
        }
        let sec = m["header"]["stamp"]["sec"].as_i64().unwrap();
        let nsec = m["header"]["stamp"]["nanosec"].as_i64().unwrap();
        stamps.push(sec * 1_000_000_000 + nsec);
    }
    // Bag time, at most 2 pictures per second of it.
    assert!(stamps[0] > 1_600_000_000_000_000_000, "{stamps:?}");
    assert!(stamps[1] - stamps[0] >= 500_000_000, "{stamps:?}");
}

#[test]
fn tactile_view_shows_the_live_hand_classes_and_latency() {
    let dir = tempfile::tempdir().unwrap();
    let (obj, props) = random_models(dir.path());
    let bag = repo_root().join("models/demo/bowl_00");
    let script = format!(
        r#"
timeout 120 "$TACTILE" run $TACTILE_IF --object-model {obj} --properties-model {props} --ros-args -r __ns:=/left -p publish_hand_frame:=true 2> run.err &
rp=$!
timeout 90 "$TACTILE" view $TACTILE_IF --namespace /left --plain --count 3 --timeout 80 > view.txt &
vp=$!
sleep 3
timeout 90 "$TACTILE" replay $TACTILE_IF {bag} --wait-for-subscribers 2 --wait-timeout 60
wait $vp
kill -TERM $rp
wait $rp
"#,
        obj = obj.display(),
        props = props.display(),
        bag = bag.display()
    );
    let (ok, out, err) = run_isolated(&script, dir.path());
    assert!(ok, "script failed:\n{err}\n{out}");
    let text = std::fs::read_to_string(dir.path().join("view.txt")).unwrap();
    // The last screen: a hand with values, the three classes, three properties, a latency.
    let screens: Vec<&str> = text.split("tactile view  ").collect();
    let last = screens.last().unwrap();
    assert!(
        last.starts_with("/left/tactile/inference, /left/tactile/hand_frame"),
        "{last}"
    );
    for label in netns::OBJECTS {
        assert!(text.contains(label), "{label} missing:\n{text}");
    }
    // One level and confidence per property (`softness medium 41.2 %`), not nine numbers.
    for property in tactile_dataset::PROPERTY_GROUPS {
        assert!(
            tactile_dataset::PROPERTY_LEVELS
                .iter()
                .any(|level| last.contains(&format!("{property} {level} "))),
            "{property}: {last}"
        );
    }
    assert!(!last.contains("softness_high"), "{last}");
    assert!(
        last.contains("latency ") && last.contains(" ms (median "),
        "{last}"
    );
    // Screens are separated by an empty line; the hand is the first 18 lines of one.
    let last_screen = text.trim_end().rsplit("\n\n").next().unwrap();
    let hand_rows: Vec<&str> = last_screen.lines().take(18).collect();
    // Some taxel at the darkest and some at the brightest shade (each frame spans its range).
    assert!(hand_rows.iter().any(|l| l.contains("..")), "{last_screen}");
    assert!(hand_rows.iter().any(|l| l.contains("@@")), "{last_screen}");
    assert!(!last_screen.contains("no hand frame yet"), "{last_screen}");
}
