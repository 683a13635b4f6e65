//! Datasets on disk: `NAME/train/images/000.png` beside `NAME/train/masks/000.png`, and the same
//! under `test/`. An image and its mask share a file name; a mask is 8-bit grey, non-zero on the
//! object. `test/` is never used for training.

use opencv::core::{Mat, Vector};
use opencv::imgcodecs;
use opencv::prelude::*;
use std::path::{Path, PathBuf};

/// One image and its true mask.
pub struct LabelledImage {
    /// File name (shared by the image and its mask).
    pub name: String,
    /// BGR, 8 bits per channel.
    pub image: Mat,
    /// Single-channel, non-zero on the object.
    pub mask: Mat,
}

impl LabelledImage {
    /// A deep copy (a `Mat` clone shares pixels).
    pub fn try_clone(&self) -> opencv::Result<LabelledImage> {
        Ok(LabelledImage {
            name: self.name.clone(),
            image: self.image.try_clone()?,
            mask: self.mask.try_clone()?,
        })
    }
}

/// The images of one split, in file-name order.
#[derive(Default)]
pub struct Split {
    pub images: Vec<LabelledImage>,
}

impl Split {
    /// The split without the images at `indices` (say, those held out to choose a detector).
    pub fn without(&self, indices: &[usize]) -> opencv::Result<Split> {
        let images = self
            .images
            .iter()
            .enumerate()
            .filter(|(i, _)| !indices.contains(i))
            .map(|(_, li)| li.try_clone())
            .collect::<opencv::Result<_>>()?;
        Ok(Split { images })
    }

    /// The images at `indices` only, in that order (say, those held out).
    pub fn only(&self, indices: &[usize]) -> opencv::Result<Split> {
        let images = indices
            .iter()
            .map(|&i| self.images[i].try_clone())
            .collect::<opencv::Result<_>>()?;
        Ok(Split { images })
    }

    pub fn len(&self) -> usize {
        self.images.len()
    }
    pub fn is_empty(&self) -> bool {
        self.images.is_empty()
    }
    /// The images as evolver samples.
    pub fn samples(&self) -> Result<Vec<cgp::Sample>, DatasetError> {
        self.images
            .iter()
            .map(|li| {
                cgp::Sample::new(&li.image, &li.mask).map_err(|e| DatasetError::Sample {
                    name: li.name.clone(),
                    problem: e.to_string(),
                })
            })
            .collect()
    }
}

/// A training split and, where there is one, a test split.
pub struct Dataset {
    pub name: String,
    pub train: Split,
    pub test: Split,
    /// Things worth telling the user that do not stop the run (an all-empty mask, no test split).
    pub warnings: Vec<String>,
}

#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error("{0}: no such dataset folder")]
    NoFolder(PathBuf),
    #[error("{0}: missing folder (a dataset has train/images and train/masks, and test/ alike)")]
    MissingFolder(PathBuf),
    #[error("{0}: no PNG images in this folder")]
    Empty(PathBuf),
    #[error("{image}: no mask for this image (expected {mask})")]
    MissingMask { image: PathBuf, mask: PathBuf },
    #[error("{0}: cannot be read as an image")]
    Unreadable(PathBuf),
    #[error("{mask}: the mask is {mask_w}x{mask_h} but its image is {image_w}x{image_h}")]
    SizeMismatch {
        mask: PathBuf,
        mask_w: i32,
        mask_h: i32,
        image_w: i32,
        image_h: i32,
    },
    #[error("{0}: {1}")]
    Io(PathBuf, std::io::Error),
    #[error("{name}: {problem}")]
    Sample { name: String, problem: String },
    #[error("{0}: cannot be written")]
    Unwritable(PathBuf),
    #[error("OpenCV")]
    OpenCv(#[from] opencv::Error),
}

fn png_names(dir: &Path) -> Result<Vec<String>, DatasetError> {
    if !dir.is_dir() {
        return Err(DatasetError::MissingFolder(dir.to_path_buf()));
    }
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .map_err(|e| DatasetError::Io(dir.to_path_buf(), e))?
        .filter_map(|entry| entry.ok())
        .map(|entry| entry.file_name().to_string_lossy().into_owned())
        .filter(|name| name.to_ascii_lowercase().ends_with(".png"))
        .collect();
    names.sort();
    Ok(names)
}

fn read(path: &Path, flags: i32) -> Result<Mat, DatasetError> {
    let mat =
        imgcodecs::imread(path, flags).map_err(|_| DatasetError::Unreadable(path.to_path_buf()))?;
    if mat.empty() {
        return Err(DatasetError::Unreadable(path.to_path_buf()));
    }
    Ok(mat)
}

/// Checks that a mask (at `mask_at`, for messages: a path, or `masks[3]` from Python) fits its
/// image; an empty mask is a warning, returned.
pub fn check_pair(mask_at: &Path, image: &Mat, mask: &Mat) -> Result<Option<String>, DatasetError> {
    if image.size()? != mask.size()? {
        return Err(DatasetError::SizeMismatch {
            mask: mask_at.to_path_buf(),
            mask_w: mask.cols(),
            mask_h: mask.rows(),
            image_w: image.cols(),
            image_h: image.rows(),
        });
    }
    Ok((opencv::core::count_non_zero(mask)? == 0).then(|| {
        format!(
            "{}: the mask is empty (no object pixels)",
            mask_at.display()
        )
    }))
}

/// Reads one split folder (`train/` or `test/`).
pub fn load_split(dir: &Path, warnings: &mut Vec<String>) -> Result<Split, DatasetError> {
    let (images_dir, masks_dir) = (dir.join("images"), dir.join("masks"));
    let names = png_names(&images_dir)?;
    if !masks_dir.is_dir() {
        return Err(DatasetError::MissingFolder(masks_dir));
    }
    if names.is_empty() {
        return Err(DatasetError::Empty(images_dir));
    }
    let mut images = Vec::with_capacity(names.len());
    for name in names {
        let (image_path, mask_path) = (images_dir.join(&name), masks_dir.join(&name));
        if !mask_path.is_file() {
            return Err(DatasetError::MissingMask {
                image: image_path,
                mask: mask_path,
            });
        }
        let image = read(&image_path, imgcodecs::IMREAD_COLOR)?;
        let mask = read(&mask_path, imgcodecs::IMREAD_GRAYSCALE)?;
        if let Some(warning) = check_pair(&mask_path, &image, &mask)? {
            warnings.push(warning);
        }
        images.push(LabelledImage { name, image, mask });
    }
    Ok(Split { images })
}

impl Dataset {
    /// Reads a dataset folder. `train/` must exist; a missing `test/` is a warning.
    pub fn load(dir: &Path) -> Result<Dataset, DatasetError> {
        if !dir.is_dir() {
            return Err(DatasetError::NoFolder(dir.to_path_buf()));
        }
        let mut warnings = Vec::new();
        let train = load_split(&dir.join("train"), &mut warnings)?;
        let test = if dir.join("test").exists() {
            load_split(&dir.join("test"), &mut warnings)?
        } else {
            warnings.push(format!(
                "{}: no test split; only training scores will be reported",
                dir.display()
            ));
            Split::default()
        };
        let name = dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "dataset".into());
        Ok(Dataset {
            name,
            train,
            test,
            warnings,
        })
    }

    /// Writes the dataset in the layout [`Dataset::load`] reads (an empty split is not written).
    pub fn write(&self, dir: &Path) -> Result<(), DatasetError> {
        for (split, folder) in [(&self.train, "train"), (&self.test, "test")] {
            if split.is_empty() {
                continue;
            }
            for sub in ["images", "masks"] {
                let d = dir.join(folder).join(sub);
                std::fs::create_dir_all(&d).map_err(|e| DatasetError::Io(d.clone(), e))?;
            }
            for li in &split.images {
                for (sub, mat) in [("images", &li.image), ("masks", &li.mask)] {
                    let path = dir.join(folder).join(sub).join(&li.name);
                    let ok = imgcodecs::imwrite(&path, mat, &Vector::new())?;
                    if !ok {
                        return Err(DatasetError::Unwritable(path));
                    }
                }
            }
        }
        Ok(())
    }
}
