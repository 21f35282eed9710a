//! The pictures end to end through the CLI, on small seeded synthetic corpora: saliency maps
//! (from a dataset and from a bag), the evaluation plots, the comparison plots and the HTML
//! report, which headless Chromium renders and this test reads back.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use tactile_layout::Layout;
use tactile_viz::colour::blue_to_red;
use tactile_viz::hand::{BACKGROUND, FINGER};
use tactile_viz::{HandPicture, Image};

fn run_ok(args: &[&str]) -> (String, String) {
    let out = common::tactile().args(args).output().unwrap();
    assert!(
        out.status.success(),
        "tactile {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    (
        String::from_utf8(out.stdout).unwrap(),
        String::from_utf8(out.stderr).unwrap(),
    )
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Decodes a PNG written by the CLI.
fn load_png(path: &Path) -> Image {
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut r = png::Decoder::new(std::io::BufReader::new(file))
        .read_info()
        .unwrap();
    let mut buf = vec![0; r.output_buffer_size().unwrap()];
    let info = r.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb, "{}", path.display());
    buf.truncate(info.buffer_size());
    Image {
        width: info.width,
        height: info.height,
        data: buf,
    }
}

/// Distinct colours in a picture (a blank one has one).
fn colours(im: &Image) -> usize {
    let mut c: Vec<[u8; 3]> = im
        .data
        .chunks_exact(3)
        .map(|p| [p[0], p[1], p[2]])
        .collect();
    c.sort_unstable();
    c.dedup();
    c.len()
}

/// Whether `c` is (within rounding) a colour of the blue-to-red map.
fn on_blue_to_red(c: [u8; 3]) -> bool {
    (0..=1000).any(|k| {
        let m = blue_to_red(k as f32 / 1000.0);
        (0..3).all(|i| (m[i] as i16 - c[i] as i16).abs() <= 2)
    })
}

/// Checks a saliency figure: three hand pictures side by side, every taxel of the
/// Grad-CAM++ panel on the blue-to-red map, padding cells left blank, something coloured in
/// the guided panel.
fn check_saliency_png(path: &Path, layout: &Layout) {
    let im = load_png(path);
    let pic = HandPicture::new(layout);
    let (w_bar, h) = pic.size(true);
    let (w_plain, _) = pic.size(false);
    assert_eq!(
        (im.width, im.height),
        (2 * w_bar + w_plain + 16, h),
        "{}",
        path.display()
    );
    assert!(colours(&im) > 50, "{} looks blank", path.display());
    let cam_x = w_bar + 8;
    let guided_x = 2 * (w_bar + 8);
    let mut guided_coloured = 0;
    for p in layout.patches() {
        for &cell in &p.taxel_cells {
            let (row, col) = (cell / 16, cell % 16);
            let (x, y) = pic.cell_centre(row, col);
            let c = im.pixel(cam_x + x, y).unwrap();
            assert!(
                on_blue_to_red(c),
                "{}: Grad-CAM++ taxel ({row},{col}) is {c:?}, not on the blue-to-red map",
                path.display()
            );
            let g = im.pixel(guided_x + x, y).unwrap();
            if g.iter().any(|&v| (v as i16 - 128).abs() > 12) {
                guided_coloured += 1;
            }
        }
    }
    assert!(
        guided_coloured > 0,
        "{}: guided panel all grey",
        path.display()
    );
    // Thumb padding at the top of the hand map (outside the hand) and a fingertip's corner
    // cell (on the finger): no taxel drawn.
    for (row, col, want) in [(0u16, 13u16, BACKGROUND), (0, 1, FINGER)] {
        let (x, y) = pic.cell_centre(row, col);
        for panel in [0, cam_x, guided_x] {
            assert_eq!(
                im.pixel(panel + x, y),
                Some(want),
                "{}: padding ({row},{col}) drawn at panel x {panel}",
                path.display()
            );
        }
    }
}

fn check_plot(path: &Path, min_w: u32, min_h: u32) -> Image {
    let im = load_png(path);
    assert!(
        im.width >= min_w && im.height >= min_h,
        "{}: {}x{}",
        path.display(),
        im.width,
        im.height
    );
    assert!(colours(&im) > 20, "{} looks blank", path.display());
    im
}

fn train(data: &Path, task: &str, arch: &str, out: &Path, epochs: &str) {
    run_ok(&[
        "train",
        "--arch",
        arch,
        "--task",
        task,
        "--data",
        s(data),
        "--out",
        s(out),
        "--epochs",
        epochs,
        "--lr",
        "0.001",
    ]);
}

#[test]
fn saliency_plots_and_comparison_for_a_small_recognition_corpus() {
    let layout = Layout::default_layout().unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let corpus = tmp.path().join("corpus");
    run_ok(&[
        "sim",
        "--task",
        "object",
        "--objects",
        "baseball,bowl,tuna_can",
        "--trials",
        "4",
        "--seed",
        "8",
        "--out",
        s(&corpus),
    ]);
    let data = tmp.path().join("obj.safetensors");
    run_ok(&["dataset", s(&corpus), "--out", s(&data)]);
    let iv = tmp.path().join("iv.safetensors");
    let vi = tmp.path().join("vi.safetensors");
    train(&data, "object", "IV", &iv, "3");
    train(&data, "object", "VI", &vi, "2");

    // Saliency from the dataset, all samples of one class.
    let sal = tmp.path().join("saliency");
    let (out, _) = run_ok(&[
        "saliency",
        "--model",
        s(&iv),
        "--data",
        s(&data),
        "--class",
        "bowl",
        "--samples",
        "2",
        "--out",
        s(&sal),
    ]);
    let files: Vec<PathBuf> = out
        .lines()
        .map(|l| PathBuf::from(l.split_whitespace().next().unwrap()))
        .collect();
    assert_eq!(files.len(), 2, "{out}");
    for f in &files {
        assert!(
            f.to_str().unwrap().ends_with("-bowl.png"),
            "{}",
            f.display()
        );
        check_saliency_png(f, &layout);
    }
    assert!(out.contains("true bowl"), "{out}");

    // Saliency of architecture VI (15 patch regions in the last layer) from a bag.
    let bag = std::fs::read_dir(&corpus)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.is_dir())
        .unwrap();
    let bag_sal = tmp.path().join("bag-saliency");
    let (out, _) = run_ok(&[
        "saliency",
        "--model",
        s(&vi),
        "--bag",
        s(&bag),
        "--samples",
        "1",
        "--out",
        s(&bag_sal),
    ]);
    let f = PathBuf::from(out.split_whitespace().next().unwrap());
    assert!(out.contains("conv3 (patch)"), "{out}");
    check_saliency_png(&f, &layout);

    // Bad input: a class the model lacks, a dataset for another task.
    let bad = common::tactile()
        .args([
            "saliency",
            "--model",
            s(&iv),
            "--data",
            s(&data),
            "--class",
            "teapot",
        ])
        .args(["--out", s(&sal)])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("teapot") && err.lines().count() == 1, "{err}");

    // eval --plots: the confusion matrix and the training curves.
    let plots = tmp.path().join("plots");
    run_ok(&[
        "eval",
        "--model",
        s(&iv),
        "--data",
        s(&data),
        "--plots",
        s(&plots),
    ]);
    let conf = check_plot(&plots.join("confusion.png"), 200, 150);
    // The diagonal is the darkest blue of the map when a class is recognised throughout;
    // at least the picture holds the matrix's dark end or mid shades.
    assert!(
        conf.data
            .chunks_exact(3)
            .any(|p| p[2] as i16 > p[0] as i16 + 60 && p[2] > 100),
        "no blue cells in the confusion matrix"
    );
    let training = check_plot(&plots.join("training.png"), 600, 300);
    assert!(
        training
            .data
            .chunks_exact(3)
            .any(|p| p == tactile_viz::plots::PALETTE[1]),
        "no held-out curve"
    );

    // plot compare (Fig. 6) and plot errors (Fig. 7) from the models' saved metrics.
    let compare = tmp.path().join("compare.png");
    let (out, _) = run_ok(&["plot", "compare", s(&iv), s(&vi), "--out", s(&compare)]);
    assert!(out.contains("IV ") && out.contains("VI "), "{out}");
    check_plot(&compare, 400, 300);
    let errors = tmp.path().join("errors.png");
    run_ok(&["plot", "errors", s(&iv), s(&vi), "--out", s(&errors)]);
    check_plot(&errors, 200, 100);
    let training2 = tmp.path().join("training2.png");
    run_ok(&[
        "plot",
        "training",
        s(&iv.with_extension("train.jsonl")),
        "--out",
        s(&training2),
    ]);
    let training2 = check_plot(&training2, 600, 300);
    assert_eq!(
        (training2.width, training2.height),
        (training.width, training.height)
    );
    // A dataset is not an evaluation.
    let bad = common::tactile()
        .args(["plot", "compare", s(&data), "--out", s(&compare)])
        .output()
        .unwrap();
    assert!(!bad.status.success());

    // tactile compare: the linear, SVM and ResNet-18 baselines beside the two models, same
    // evaluation.
    let chart = tmp.path().join("baselines.png");
    let (out, err) = run_ok(&[
        "compare",
        "--data",
        s(&data),
        "--model",
        s(&iv),
        "--model",
        s(&vi),
        "--resnet-epochs",
        "2",
        "--json",
        "--out",
        s(&chart),
    ]);
    let rows: Vec<serde_json::Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let names: Vec<&str> = rows.iter().map(|r| r["name"].as_str().unwrap()).collect();
    assert_eq!(names.len(), 5, "{out}");
    assert!(
        names[0].starts_with("MS-CNN IV") && names[1].starts_with("MS-CNN VI"),
        "{out}"
    );
    assert_eq!(&names[2..], ["linear", "SVM", "ResNet-18"]);
    assert!(err.contains("compare: ResNet-18 epoch 2/2: loss "), "{err}");
    let unknown = common::tactile()
        .args(["compare", "--data", s(&data), "--baselines", "linear,vgg"])
        .output()
        .unwrap();
    assert!(!unknown.status.success());
    assert!(
        String::from_utf8_lossy(&unknown.stderr).contains("unknown baseline \"vgg\""),
        "{}",
        String::from_utf8_lossy(&unknown.stderr)
    );
    for r in &rows {
        let m = r["mean_percent"].as_f64().unwrap();
        assert!((0.0..=100.0).contains(&m), "{r}");
        assert_eq!(r["split"], "trial_test");
    }
    check_plot(&chart, 500, 400);

    // The report, rendered by Chromium.
    let report = tmp.path().join("report.html");
    run_ok(&[
        "report",
        "--model",
        s(&iv),
        "--data",
        s(&data),
        "--samples",
        "2",
        "--out",
        s(&report),
    ]);
    let html = std::fs::read_to_string(&report).unwrap();
    assert!(!html.contains("src=\"http") && !html.contains("href=\"http"));
    let dom = chromium(&["--dump-dom"], &report, tmp.path());
    // Confusion, training, two saliency figures: all decoded by the browser.
    assert!(
        dom.contains("data-figures-shown=\"4\" data-figures=\"4\""),
        "Chromium did not show the 4 figures: {}",
        dom.lines()
            .find(|l| l.contains("render-check"))
            .unwrap_or("")
    );
    assert!(dom.contains("4 of 4 figures shown"));
    assert!(dom.contains("<h2>Architecture IV</h2>"));
    assert!(dom.contains("id=\"per-class\""));
    for label in ["baseball", "bowl", "tuna_can"] {
        assert!(
            dom.contains(label),
            "{label} missing from the rendered page"
        );
    }
    let shot = tmp.path().join("report.png");
    chromium(
        &[
            "--window-size=1200,3000",
            &format!("--screenshot={}", s(&shot)),
        ],
        &report,
        tmp.path(),
    );
    let shot = check_plot(&shot, 1200, 3000);
    // The screenshot shows the pictures, not just text: many colours.
    assert!(
        colours(&shot) > 200,
        "the rendered report shows no pictures"
    );
}

#[test]
fn roc_curves_for_a_small_properties_corpus() {
    let tmp = tempfile::tempdir().unwrap();
    let corpus = tmp.path().join("corpus");
    run_ok(&[
        "sim",
        "--task",
        "properties",
        "--objects",
        "plastic_apple,sponge,canned_food,water_bottle_full,foam_ball,metal_box",
        "--trials",
        "1",
        "--seed",
        "5",
        "--out",
        s(&corpus),
    ]);
    let data = tmp.path().join("props.safetensors");
    run_ok(&["dataset", s(&corpus), "--out", s(&data)]);
    let model = tmp.path().join("props-iv.safetensors");
    train(&data, "properties", "IV", &model, "2");
    let plots = tmp.path().join("plots");
    // The paper's per-sample test split: the default, one held-out trial of six, has one
    // label combination, so no label has both classes for a ROC curve.
    run_ok(&[
        "eval",
        "--model",
        s(&model),
        "--data",
        s(&data),
        "--split",
        "test",
        "--plots",
        s(&plots),
    ]);
    let roc = check_plot(&plots.join("roc.png"), 600, 400);
    // At least two labels' curves are drawn, in their own colours.
    let drawn = tactile_viz::plots::PALETTE
        .iter()
        .filter(|c| roc.data.chunks_exact(3).filter(|p| p == *c).count() > 50)
        .count();
    assert!(drawn >= 2, "{drawn} ROC curves visible");
    let layout = Layout::default_layout().unwrap();
    let sal = tmp.path().join("saliency");
    let (out, _) = run_ok(&[
        "saliency",
        "--model",
        s(&model),
        "--data",
        s(&data),
        "--class",
        "softness_high",
        "--samples",
        "1",
        "--out",
        s(&sal),
    ]);
    let f = PathBuf::from(out.split_whitespace().next().unwrap());
    assert!(f.to_str().unwrap().ends_with("-softness_high.png"));
    check_saliency_png(&f, &layout);
}

/// Runs headless Chromium on `page` with `args` and returns its stdout. Fails with a clear
/// message when Chromium is not installed (the report test must not pass silently).
fn chromium(args: &[&str], page: &Path, scratch: &Path) -> String {
    let bin = std::env::var("CHROMIUM").unwrap_or_else(|_| "chromium".into());
    let profile = tempfile::tempdir_in(scratch).unwrap();
    let mut child = match Command::new(&bin)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--hide-scrollbars",
        ])
        .arg(format!("--user-data-dir={}", s(profile.path())))
        .args(args)
        .arg(format!("file://{}", s(page)))
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
    {
        Ok(c) => c,
        Err(e) => panic!(
            "cannot run {bin:?} ({e}): the report test renders the page in headless Chromium; \
             install it (Debian: apt-get install chromium) or set CHROMIUM to its path"
        ),
    };
    // Read stdout while it runs: a DOM larger than the pipe would block it otherwise.
    let mut stdout = child.stdout.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut out = String::new();
        std::io::Read::read_to_string(&mut stdout, &mut out).map(|_| out)
    });
    let deadline = Instant::now() + Duration::from_secs(90);
    loop {
        match child.try_wait().unwrap() {
            Some(status) => {
                assert!(status.success(), "chromium {args:?} failed: {status}");
                return reader.join().unwrap().unwrap();
            }
            None if Instant::now() > deadline => {
                let _ = child.kill();
                let _ = child.wait();
                panic!("chromium {args:?} did not finish in 90 s");
            }
            None => std::thread::sleep(Duration::from_millis(100)),
        }
    }
}
