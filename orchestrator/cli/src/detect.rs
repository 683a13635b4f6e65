//! `evovis detect`: many detectors over a folder of frames, in parallel, with where each one
//! places its object in every frame.

use crate::evaluate::make_detector;
use anyhow::{bail, Context};
use detectors::{Detector, MaskSummary};
use orchestrator::files::{write_atomic, write_png};
use rayon::prelude::*;
use std::path::PathBuf;
use std::time::Instant;

#[derive(clap::Args)]
pub struct DetectArgs {
    /// Folder of frames (PNG or JPEG).
    images: PathBuf,
    /// A detector.json; repeat for several. All run on every frame.
    #[arg(long = "detector", required = true)]
    detectors: Vec<PathBuf>,
    /// Folder for masks (one sub-folder per detector) and detections.csv / detections.json.
    #[arg(long)]
    out: PathBuf,
}

#[derive(serde::Serialize)]
struct Detection {
    frame: String,
    detector: String,
    #[serde(flatten)]
    summary: MaskSummary,
}

pub fn run(args: DetectArgs) -> anyhow::Result<()> {
    let mut detectors: Vec<Box<dyn Detector>> = Vec::new();
    for path in &args.detectors {
        let spec = path.to_string_lossy();
        if !spec.ends_with(".json") {
            bail!(
                "--detector {}: expected a detector .json file",
                path.display()
            );
        }
        detectors.push(make_detector(&spec, &[], 0)?.0);
    }
    let mut names: Vec<String> = detectors.iter().map(|d| d.name()).collect();
    // Two detectors of the same name would write into one folder: number them.
    for i in 0..names.len() {
        if names[..i].contains(&names[i]) {
            names[i] = format!("{}-{}", names[i], i + 1);
        }
    }
    let frames = image_files(&args.images)?;
    for name in &names {
        let dir = args.out.join(name);
        std::fs::create_dir_all(&dir)
            .with_context(|| format!("{}: cannot create", dir.display()))?;
    }
    let started = Instant::now();
    let per_frame: Vec<Vec<Detection>> = frames
        .par_iter()
        .map(|frame| -> anyhow::Result<Vec<Detection>> {
            let image = opencv::imgcodecs::imread(frame, opencv::imgcodecs::IMREAD_COLOR)
                .ok()
                .filter(|m| !opencv::prelude::MatTraitConst::empty(m))
                .with_context(|| format!("{}: cannot be read as an image", frame.display()))?;
            let stem = frame
                .file_stem()
                .unwrap_or_default()
                .to_string_lossy()
                .into_owned();
            detectors
                .par_iter()
                .zip(&names)
                .map(|(d, name)| {
                    let (mask, summary) = d
                        .detect(&image)
                        .with_context(|| frame.display().to_string())?;
                    write_png(&args.out.join(name).join(format!("{stem}.png")), &mask)?;
                    Ok(Detection {
                        frame: stem.clone(),
                        detector: name.clone(),
                        summary,
                    })
                })
                .collect()
        })
        .collect::<anyhow::Result<_>>()?;
    let secs = started.elapsed().as_secs_f64();
    let detections: Vec<Detection> = per_frame.into_iter().flatten().collect();
    let csv = detections_csv(&detections);
    write_atomic(&args.out.join("detections.csv"), csv.as_bytes())?;
    write_atomic(
        &args.out.join("detections.json"),
        serde_json::to_string_pretty(&detections)?.as_bytes(),
    )?;
    println!(
        "{} frames × {} detectors in {:.2} s: {:.1} frames/s ({:.1} detector-frames/s), masks and detections in {}",
        frames.len(),
        detectors.len(),
        secs,
        frames.len() as f64 / secs,
        (frames.len() * detectors.len()) as f64 / secs,
        args.out.display()
    );
    Ok(())
}

/// The PNG and JPEG files in `folder`, in name order; none is an error naming the folder.
fn image_files(folder: &std::path::Path) -> anyhow::Result<Vec<PathBuf>> {
    let mut frames: Vec<PathBuf> = std::fs::read_dir(folder)
        .with_context(|| format!("{}: cannot list the frames folder", folder.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            matches!(
                p.extension()
                    .and_then(|e| e.to_str())
                    .map(|e| e.to_ascii_lowercase())
                    .as_deref(),
                Some("png" | "jpg" | "jpeg")
            )
        })
        .collect();
    frames.sort();
    if frames.is_empty() {
        bail!("{}: no PNG or JPEG frames", folder.display());
    }
    Ok(frames)
}

/// One line per detection: frame, detector, area, centroid and bounding box.
fn detections_csv(detections: &[Detection]) -> String {
    let mut csv =
        String::from("frame,detector,area,centroid_u,centroid_v,bbox_x,bbox_y,bbox_w,bbox_h\n");
    for d in detections {
        let (u, v) = d
            .summary
            .centroid
            .map(|(u, v)| (format!("{u:.2}"), format!("{v:.2}")))
            .unwrap_or_default();
        let (x, y, w, h) = d
            .summary
            .bbox
            .map(|(x, y, w, h)| (x.to_string(), y.to_string(), w.to_string(), h.to_string()))
            .unwrap_or_default();
        csv.push_str(&format!(
            "{},{},{},{u},{v},{x},{y},{w},{h}\n",
            d.frame, d.detector, d.summary.area
        ));
    }
    csv
}
