//! NumPy arrays in and out: images as `uint8` H×W×3 (BGR, as OpenCV reads them, or RGB when the
//! caller says so), masks as H×W `uint8` (non-zero on the object) or `bool`.
//!
//! Every array is copied into an OpenCV `Mat` while the interpreter is held, so the work after it
//! runs without the GIL on data Python cannot change underneath it. A non-contiguous array (a
//! slice, a transposed view) is read in its logical order; any other dtype or shape is refused,
//! naming the argument, the index and what was given.

use numpy::ndarray::{ArrayView2, ArrayView3};
use numpy::{
    PyArray2, PyArray3, PyArrayDyn, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods,
};
use opencv::core::{Mat, Scalar, CV_8UC1, CV_8UC3};
use opencv::prelude::*;
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use std::path::Path;

use crate::errors::error;

/// The untyped array `obj` is, or a TypeError naming `what`.
fn array<'py>(
    obj: &Bound<'py, PyAny>,
    what: &str,
    wanted: &str,
) -> PyResult<Bound<'py, PyUntypedArray>> {
    obj.cast::<PyUntypedArray>().cloned().map_err(|_| {
        let kind = obj
            .get_type()
            .name()
            .map(|n| n.to_string())
            .unwrap_or_else(|_| "?".into());
        PyTypeError::new_err(format!(
            "{what}: expected a NumPy array ({wanted}), got a {kind}"
        ))
    })
}

fn shape_text(shape: &[usize]) -> String {
    match shape {
        [one] => format!("({one},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

fn dtype_text(a: &Bound<'_, PyUntypedArray>) -> String {
    a.dtype().to_string()
}

fn mat(rows: usize, cols: usize, typ: i32, bytes: impl Iterator<Item = u8>) -> PyResult<Mat> {
    let mut m = Mat::new_rows_cols_with_default(rows as i32, cols as i32, typ, Scalar::all(0.0))
        .map_err(error)?;
    let data = m.data_bytes_mut().map_err(error)?;
    for (d, b) in data.iter_mut().zip(bytes) {
        *d = b;
    }
    Ok(m)
}

/// One image: `uint8`, shape (height, width, 3), BGR unless `rgb`.
pub fn image(obj: &Bound<'_, PyAny>, what: &str, rgb: bool) -> PyResult<Mat> {
    let a = array(obj, what, "uint8, height × width × 3")?;
    let shape = a.shape().to_vec();
    let Ok(typed) = a.cast::<PyArrayDyn<u8>>() else {
        return Err(PyTypeError::new_err(format!(
            "{what}: dtype {}, expected uint8 (an 8-bit image; convert with .astype(numpy.uint8))",
            dtype_text(&a)
        )));
    };
    if shape.len() != 3 || shape[2] != 3 || shape[0] == 0 || shape[1] == 0 {
        return Err(PyValueError::new_err(format!(
            "{what}: shape {}, expected (height, width, 3): a colour image, {} channel order",
            shape_text(&shape),
            if rgb { "RGB" } else { "BGR" }
        )));
    }
    let readonly = typed.readonly();
    let view: ArrayView3<u8> = readonly
        .as_array()
        .into_dimensionality()
        .expect("three axes, checked");
    let bgr = mat(shape[0], shape[1], CV_8UC3, view.iter().copied())?;
    if !rgb {
        return Ok(bgr);
    }
    let mut swapped = Mat::default();
    opencv::imgproc::cvt_color_def(&bgr, &mut swapped, opencv::imgproc::COLOR_RGB2BGR)
        .map_err(error)?;
    Ok(swapped)
}

/// One mask: shape (height, width), `uint8` (non-zero on the object, as mask files are) or
/// `bool` (True on the object, stored as 255).
pub fn mask(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Mat> {
    let a = array(obj, what, "uint8 or bool, height × width")?;
    let shape = a.shape().to_vec();
    let bad_shape = shape.len() != 2 || shape[0] == 0 || shape[1] == 0;
    if let Ok(typed) = a.cast::<PyArrayDyn<u8>>() {
        if !bad_shape {
            let readonly = typed.readonly();
            let view: ArrayView2<u8> = readonly.as_array().into_dimensionality().expect("two axes");
            return mat(shape[0], shape[1], CV_8UC1, view.iter().copied());
        }
    } else if let Ok(typed) = a.cast::<PyArrayDyn<bool>>() {
        if !bad_shape {
            let readonly = typed.readonly();
            let view: ArrayView2<bool> =
                readonly.as_array().into_dimensionality().expect("two axes");
            return mat(
                shape[0],
                shape[1],
                CV_8UC1,
                view.iter().map(|&b| if b { 255 } else { 0 }),
            );
        }
    } else {
        return Err(PyTypeError::new_err(format!(
            "{what}: dtype {}, expected uint8 (non-zero on the object) or bool",
            dtype_text(&a)
        )));
    }
    Err(PyValueError::new_err(format!(
        "{what}: shape {}, expected (height, width): one channel, non-zero on the object",
        shape_text(&shape)
    )))
}

/// Images given as a list (or tuple, or any sequence) of arrays, or as one N×H×W×3 array.
/// `what` names the argument in messages (`images[3]: …`).
pub fn images(obj: &Bound<'_, PyAny>, what: &str, rgb: bool) -> PyResult<Vec<Mat>> {
    each(obj, what, 3, |item, name| image(item, name, rgb))
}

/// Masks as a list of arrays, or one N×H×W array.
pub fn masks(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Vec<Mat>> {
    each(obj, what, 2, mask)
}

fn each(
    obj: &Bound<'_, PyAny>,
    what: &str,
    one_ndim: usize,
    mut read: impl FnMut(&Bound<'_, PyAny>, &str) -> PyResult<Mat>,
) -> PyResult<Vec<Mat>> {
    if let Ok(a) = obj.cast::<PyUntypedArray>() {
        if a.ndim() == one_ndim {
            return Err(PyValueError::new_err(format!(
                "{what}: one array of shape {}; give a list of them (or one array with a first axis for the images)",
                shape_text(a.shape())
            )));
        }
    }
    if obj.is_instance_of::<pyo3::types::PyString>() {
        return Err(PyTypeError::new_err(format!(
            "{what}: expected a list of NumPy arrays, got a string (evovis.Dataset reads a folder)"
        )));
    }
    let iter = obj
        .try_iter()
        .map_err(|_| PyTypeError::new_err(format!("{what}: expected a list of NumPy arrays")))?;
    let mut out = Vec::new();
    for (i, item) in iter.enumerate() {
        out.push(read(&item?, &format!("{what}[{i}]"))?);
    }
    if out.is_empty() {
        return Err(PyValueError::new_err(format!("{what}: no images given")));
    }
    Ok(out)
}

/// Images and their masks as a dataset split, each pair checked as a dataset folder's is
/// (`masks[3]: the mask is 80x60 but its image is 160x120`, with the arrays' shapes).
pub fn split(
    images_obj: &Bound<'_, PyAny>,
    masks_obj: &Bound<'_, PyAny>,
    names: (&str, &str),
    rgb: bool,
) -> PyResult<experiments::Split> {
    let images = images(images_obj, names.0, rgb)?;
    let masks = masks(masks_obj, names.1)?;
    if images.len() != masks.len() {
        return Err(PyValueError::new_err(format!(
            "{} and {} differ in number: {} images, {} masks",
            names.0,
            names.1,
            images.len(),
            masks.len()
        )));
    }
    let mut split = experiments::Split::default();
    for (i, (image, mask)) in images.into_iter().zip(masks).enumerate() {
        let at = format!("{}[{i}]", names.1);
        experiments::data::dataset::check_pair(Path::new(&at), &image, &mask).map_err(|e| {
            PyValueError::new_err(format!(
                "{e} (shapes ({}, {}) and ({}, {}, 3))",
                mask.rows(),
                mask.cols(),
                image.rows(),
                image.cols()
            ))
        })?;
        split.images.push(experiments::LabelledImage {
            name: format!("{i:03}"),
            image,
            mask,
        });
    }
    Ok(split)
}

/// A mask (0 or 255) as an H×W `uint8` array.
pub fn mask_array<'py>(py: Python<'py>, m: &Mat) -> PyResult<Bound<'py, PyArray2<u8>>> {
    let (rows, cols) = (m.rows() as usize, m.cols() as usize);
    let bytes = m.data_bytes().map_err(error)?.to_vec();
    let a = numpy::ndarray::Array2::from_shape_vec((rows, cols), bytes)
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(PyArray2::from_owned_array(py, a))
}

/// A BGR image as an H×W×3 `uint8` array (RGB if `rgb`).
pub fn image_array<'py>(py: Python<'py>, m: &Mat, rgb: bool) -> PyResult<Bound<'py, PyArray3<u8>>> {
    let owned;
    let m = if rgb {
        let mut swapped = Mat::default();
        opencv::imgproc::cvt_color_def(m, &mut swapped, opencv::imgproc::COLOR_BGR2RGB)
            .map_err(error)?;
        owned = swapped;
        &owned
    } else {
        m
    };
    let (rows, cols) = (m.rows() as usize, m.cols() as usize);
    let bytes = m.data_bytes().map_err(error)?.to_vec();
    let a = numpy::ndarray::Array3::from_shape_vec((rows, cols, 3), bytes)
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(PyArray3::from_owned_array(py, a))
}
