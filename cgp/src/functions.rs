//! The CGP-IP function set: every operation a node can perform.
//!
//! Each function is written exactly once, in the [`define_functions!`] table below: its name, its
//! arity, a line saying how it maps the node's genes to valid OpenCV arguments, and its body. The
//! macro turns that one body into both the interpreter (compiled Rust) and the source text that the
//! exporter emits (`stringify!`), so an exported detector runs the very code the evolver scored.
//! The helpers the bodies call ([`Params`] and friends) are shared the same way, through
//! [`SHARED_SOURCE`].
//!
//! Every image is single-channel 8-bit (`CV_8UC1`) and every function returns an image of its
//! input's size. Working in 8 bits makes every function total by construction: results saturate
//! to 0..=255, so no NaN or infinity can exist; where a body computes in floating point it guards
//! divisions and clamps before converting back.

use opencv::core::Mat;

macro_rules! shared_helpers {
    ($($item:item)*) => {
        $($item)*
        macro_rules! stringify_shared { () => { stringify!($($item)*) } }
    };
}

shared_helpers! {
    #[derive(Clone, Copy, Debug, PartialEq)]
    pub struct Params {
        pub real: f64,
        pub i0: i32,
        pub i1: i32,
        pub freq: f64,
        pub orient: f64,
    }

    impl Params {
        pub fn unit(&self) -> f64 {
            (self.real.clamp(-1.0, 1.0) + 1.0) / 2.0
        }
        pub fn level(&self) -> f64 {
            (self.unit() * 255.0).round()
        }
        pub fn gain(&self) -> f64 {
            (2.0f64).powf(2.0 * self.real.clamp(-1.0, 1.0))
        }
        pub fn ksize(&self, choices: i32) -> i32 {
            3 + 2 * (self.i0.rem_euclid(choices))
        }
        pub fn pick(&self, choices: i32) -> i32 {
            self.i1.rem_euclid(choices)
        }
    }

    pub fn lut_map(a: &opencv::core::Mat, out: &mut opencv::core::Mat, f: impl Fn(f64) -> f64) -> opencv::Result<()> {
        let table: Vec<u8> = (0..256)
            .map(|x| {
                let y = f(x as f64 / 255.0) * 255.0;
                if y.is_finite() { y.round().clamp(0.0, 255.0) as u8 } else { 0 }
            })
            .collect();
        let table = opencv::core::Mat::from_slice(&table)?;
        opencv::core::lut(a, &table, out)
    }

    pub fn shift(a: &opencv::core::Mat, out: &mut opencv::core::Mat, dx: i32, dy: i32) -> opencv::Result<()> {
        use opencv::prelude::*;
        let (w, h) = (a.cols(), a.rows());
        let dx = dx.clamp(-(w - 1), w - 1);
        let dy = dy.clamp(-(h - 1), h - 1);
        let roi = opencv::core::Rect::new((-dx).max(0), (-dy).max(0), w - dx.abs(), h - dy.abs());
        let part = a.roi(roi)?;
        opencv::core::copy_make_border(&part, out, dy.max(0), (-dy).max(0), dx.max(0), (-dx).max(0), opencv::core::BORDER_REPLICATE, opencv::core::Scalar::default())
    }

    pub fn structuring_element(p: &Params, choices: i32) -> opencv::Result<opencv::core::Mat> {
        let shapes = [opencv::imgproc::MORPH_RECT, opencv::imgproc::MORPH_ELLIPSE, opencv::imgproc::MORPH_CROSS];
        let k = p.ksize(choices);
        opencv::imgproc::get_structuring_element(shapes[p.pick(3) as usize], opencv::core::Size::new(k, k), opencv::core::Point::new(-1, -1))
    }

    pub fn morphology(a: &opencv::core::Mat, out: &mut opencv::core::Mat, op: i32, kernel: &opencv::core::Mat) -> opencv::Result<()> {
        opencv::imgproc::morphology_ex(a, out, op, kernel, opencv::core::Point::new(-1, -1), 1, opencv::core::BORDER_REPLICATE, opencv::imgproc::morphology_default_border_value()?)
    }

    pub fn input_channels(bgr: &opencv::core::Mat) -> opencv::Result<Vec<opencv::core::Mat>> {
        let mut bgr_planes = opencv::core::Vector::<opencv::core::Mat>::new();
        opencv::core::split(bgr, &mut bgr_planes)?;
        let mut hsv = opencv::core::Mat::default();
        opencv::imgproc::cvt_color(bgr, &mut hsv, opencv::imgproc::COLOR_BGR2HSV_FULL, 0)?;
        let mut hsv_planes = opencv::core::Vector::<opencv::core::Mat>::new();
        opencv::core::split(&hsv, &mut hsv_planes)?;
        let mut grey = opencv::core::Mat::default();
        opencv::imgproc::cvt_color(bgr, &mut grey, opencv::imgproc::COLOR_BGR2GRAY, 0)?;
        Ok(vec![
            bgr_planes.get(2)?, bgr_planes.get(1)?, bgr_planes.get(0)?,
            hsv_planes.get(0)?, hsv_planes.get(1)?, hsv_planes.get(2)?,
            grey,
        ])
    }

    pub fn foreground(a: &opencv::core::Mat) -> opencv::Result<opencv::core::Mat> {
        let mut fg = opencv::core::Mat::default();
        opencv::imgproc::threshold(a, &mut fg, 127.0, 255.0, opencv::imgproc::THRESH_BINARY)?;
        Ok(fg)
    }

    pub fn outlines(a: &opencv::core::Mat) -> opencv::Result<opencv::core::Vector<opencv::core::Vector<opencv::core::Point>>> {
        let mut outlines = opencv::core::Vector::<opencv::core::Vector<opencv::core::Point>>::new();
        opencv::imgproc::find_contours(&foreground(a)?, &mut outlines, opencv::imgproc::RETR_EXTERNAL, opencv::imgproc::CHAIN_APPROX_NONE, opencv::core::Point::new(0, 0))?;
        Ok(outlines)
    }

    pub fn keep_outlines(a: &opencv::core::Mat, out: &mut opencv::core::Mat, outlines: &opencv::core::Vector<opencv::core::Vector<opencv::core::Point>>, kept: &[i32]) -> opencv::Result<()> {
        use opencv::prelude::*;
        let mut filled = opencv::core::Mat::new_size_with_default(a.size()?, opencv::core::CV_8UC1, opencv::core::Scalar::all(0.0))?;
        for &i in kept {
            opencv::imgproc::draw_contours(&mut filled, outlines, i, opencv::core::Scalar::all(255.0), opencv::imgproc::FILLED, opencv::imgproc::LINE_8, &opencv::core::no_array(), i32::MAX, opencv::core::Point::new(0, 0))?;
        }
        opencv::core::bitwise_and(&filled, &foreground(a)?, out, &opencv::core::no_array())
    }

    pub fn keep_regions(a: &opencv::core::Mat, out: &mut opencv::core::Mat, least_points: usize, keep: impl Fn(&opencv::core::Vector<opencv::core::Point>) -> opencv::Result<bool>) -> opencv::Result<()> {
        let outlines = outlines(a)?;
        let mut kept = Vec::new();
        for (i, c) in outlines.iter().enumerate() {
            if c.len() >= least_points && keep(&c)? {
                kept.push(i as i32);
            }
        }
        keep_outlines(a, out, &outlines, &kept)
    }

    pub fn keep_best(a: &opencv::core::Mat, out: &mut opencv::core::Mat, score: impl Fn(&opencv::core::Vector<opencv::core::Point>) -> opencv::Result<f64>) -> opencv::Result<()> {
        let outlines = outlines(a)?;
        let mut best: Option<(i32, f64)> = None;
        for (i, c) in outlines.iter().enumerate() {
            let s = score(&c)?;
            if best.is_none_or(|(_, b)| s > b) {
                best = Some((i as i32, s));
            }
        }
        let kept: Vec<i32> = best.map(|(i, _)| i).into_iter().collect();
        keep_outlines(a, out, &outlines, &kept)
    }

    pub const SPECK: usize = 8;

    pub fn circularity(c: &opencv::core::Vector<opencv::core::Point>) -> opencv::Result<f64> {
        let perimeter = opencv::imgproc::arc_length(c, true)?;
        let area = opencv::imgproc::contour_area(c, false)?;
        Ok(if perimeter > 0.0 { (4.0 * std::f64::consts::PI * area / (perimeter * perimeter)).min(1.0) } else { 0.0 })
    }

    pub fn aspect(c: &opencv::core::Vector<opencv::core::Point>) -> opencv::Result<f64> {
        let size = opencv::imgproc::min_area_rect(c)?.size;
        let (short, long) = (size.width.min(size.height) as f64, size.width.max(size.height) as f64);
        Ok(if long > 0.0 { short / long } else { 0.0 })
    }

    pub fn solidity(c: &opencv::core::Vector<opencv::core::Point>) -> opencv::Result<f64> {
        let mut hull = opencv::core::Vector::<opencv::core::Point>::new();
        opencv::imgproc::convex_hull(c, &mut hull, false, true)?;
        let hull_area = opencv::imgproc::contour_area(&hull, false)?;
        Ok(if hull_area > 0.0 { (opencv::imgproc::contour_area(c, false)? / hull_area).min(1.0) } else { 0.0 })
    }

    pub fn centre(c: &opencv::core::Vector<opencv::core::Point>) -> opencv::Result<(f64, f64)> {
        let m = opencv::imgproc::moments(c, false)?;
        if m.m00 > 0.0 {
            return Ok((m.m10 / m.m00, m.m01 / m.m00));
        }
        let first = c.get(0)?;
        Ok((first.x as f64, first.y as f64))
    }

    pub fn output_mask(last: &opencv::core::Mat) -> opencv::Result<opencv::core::Mat> {
        let mut mask = opencv::core::Mat::default();
        opencv::imgproc::threshold(last, &mut mask, 127.0, 255.0, opencv::imgproc::THRESH_BINARY)?;
        Ok(mask)
    }
}

/// Source text of the shared helpers above ([`Params`], [`lut_map`], [`shift`],
/// [`input_channels`], [`output_mask`], …): the part of every exported detector that is not a
/// node. `stringify!` drops comments, which is why the helpers are explained here:
/// `Params` turns genes into arguments (`unit` maps the real gene to 0..1, `level` to 0..=255,
/// `gain` to 0.25..4, `ksize(n)` to an odd size 3..=2n+1, `pick(n)` chooses among n options);
/// `input_channels` splits a BGR image into the seven inputs; `output_mask` thresholds the last
/// node at 127. For the shape-aware functions: `foreground` is a > 127; `outlines` the outer
/// outlines of its 8-connected regions; `keep_regions` keeps the regions a test accepts and
/// `keep_best` the one a score ranks first, each drawn filled and intersected with the
/// foreground (so a kept region keeps its holes); `circularity`, `aspect` (short side over long
/// of the smallest enclosing rectangle), `solidity` (area over the convex hull's) and `centre`
/// (of mass of the outline) measure one outline.
pub const SHARED_SOURCE: &str = stringify_shared!();

/// Names of the input channels, in the order [`input_channels`] returns them.
pub const INPUT_NAMES: [&str; 7] = ["R", "G", "B", "H", "S", "V", "grey"];
/// How many input channels a genome reads.
pub const INPUTS: usize = INPUT_NAMES.len();

/// How a node produces its image.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// Reads an input channel chosen by the input pointer, moving the pointer by `before` ahead of
    /// the read and by `after` behind it. No pixels are touched: the pointer is resolved when the
    /// active graph is compiled.
    Pointer { before: i32, after: i32 },
    /// Computes an image from one or two earlier images.
    Pixel,
}

macro_rules! define_functions {
    // The table as written: the shape group's entries are pixel functions too, so they are
    // handed on as one pixel list, with the names of each set's own for `CLASSIC` and `is_shape`.
    (
        pointer { $( $pvariant:ident $pname:literal [$($puse:ident),*] $pdoc:literal => |$pp:ident| $pstep:expr ; )* }
        pixel { $( $variant:ident $name:literal $arity:literal [$($use:ident),*] $doc:literal => |$a:ident, $b:ident, $out:ident, $p:ident| $body:block )* }
        shape { $( $svariant:ident $sname:literal $sarity:literal [$($suse:ident),*] $sdoc:literal => |$sa:ident, $sb:ident, $sout:ident, $sp:ident| $sbody:block )* }
    ) => {
        define_functions! {
            @expand
            pointer { $( $pvariant $pname [$($puse),*] $pdoc => |$pp| $pstep ; )* }
            pixel {
                $( $variant $name $arity [$($use),*] $doc => |$a, $b, $out, $p| $body )*
                $( $svariant $sname $sarity [$($suse),*] $sdoc => |$sa, $sb, $sout, $sp| $sbody )*
            }
            classic [ $($pvariant)* $($variant)* ]
            shape [ $($svariant)* ]
        }
    };
    (
        @expand
        pointer { $( $pvariant:ident $pname:literal [$($puse:ident),*] $pdoc:literal => |$pp:ident| $pstep:expr ; )* }
        pixel { $( $variant:ident $name:literal $arity:literal [$($use:ident),*] $doc:literal => |$a:ident, $b:ident, $out:ident, $p:ident| $body:block )* }
        classic [ $($classic:ident)* ]
        shape [ $($shape:ident)* ]
    ) => {
        /// One operation of the function set. Serialised by name.
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
        pub enum Function { $($pvariant,)* $($variant,)* }

        impl Function {
            /// Every function, in a fixed order.
            pub const ALL: &'static [Function] = &[$(Function::$pvariant,)* $(Function::$variant,)*];

            /// The classic set ([`crate::FunctionSet::Classic`]): every function but the shape-aware ones.
            pub const CLASSIC: &'static [Function] = &[$(Function::$classic,)*];

            /// Whether the function knows a shape (keeps or draws regions by their geometry), and
            /// so is only in [`crate::FunctionSet::Shape`].
            pub fn is_shape(self) -> bool {
                matches!(self, $(Function::$shape)|*)
            }

            /// The name used in detector files and exported code.
            pub fn name(self) -> &'static str {
                match self { $(Function::$pvariant => $pname,)* $(Function::$variant => $name,)* }
            }

            /// How many earlier images the function reads (0 for the pointer functions).
            pub fn arity(self) -> usize {
                match self { $(Function::$pvariant => 0,)* $(Function::$variant => $arity,)* }
            }

            /// What the function does and how it maps its genes to arguments.
            pub fn doc(self) -> &'static str {
                match self { $(Function::$pvariant => $pdoc,)* $(Function::$variant => $doc,)* }
            }

            /// The genes the function reads; the others are set to zero, so that two nodes that
            /// compute the same image have equal parameters (which is what lets an offspring
            /// reuse its parent's images, and skip evaluation when only unread genes changed).
            pub fn canonical(self, p: Params) -> Params {
                #[allow(unused_mut)]
                let mut q = Params { real: 0.0, i0: 0, i1: 0, freq: 0.0, orient: 0.0 };
                match self {
                    $(Function::$pvariant => { $(q.$puse = p.$puse;)* })*
                    $(Function::$variant => { $(q.$use = p.$use;)* })*
                }
                q
            }

            /// Whether the function moves the input pointer or computes pixels.
            pub fn kind(self, params: &Params) -> Kind {
                match self {
                    $(Function::$pvariant => { #[allow(unused_variables)] let $pp = params; let (before, after): (i32, i32) = $pstep; Kind::Pointer { before, after } })*
                    $(Function::$variant => Kind::Pixel,)*
                }
            }

            /// The body's source text, exactly as [`Function::apply`] runs it. It refers to `a`, `b`
            /// (`&Mat`), `out` (`&mut Mat`) and `p` (`&Params`). `None` for pointer functions.
            pub fn source(self) -> Option<&'static str> {
                match self {
                    $(Function::$pvariant => None,)*
                    $(Function::$variant => Some(stringify!($body)),)*
                }
            }

            /// Runs a pixel function. `b` is ignored by functions of arity 1.
            ///
            /// # Panics
            /// On a pointer function, or if OpenCV rejects the call: both are bugs in this module
            /// (the property tests exercise every function on extreme genes and tiny images).
            pub fn apply(self, a: &Mat, b: &Mat, out: &mut Mat, params: &Params) {
                #[allow(unused_imports)]
                use opencv::{core, imgproc, prelude::*};
                let result: opencv::Result<()> = match self {
                    $(Function::$pvariant => panic!("pointer function {} has no pixels", $pname),)*
                    $(Function::$variant => {
                        #[allow(unused_variables)]
                        let ($a, $b, $out, $p) = (a, b, &mut *out, params);
                        (|| -> opencv::Result<()> { $body; Ok(()) })()
                    })*
                };
                if let Err(e) = result {
                    panic!("function {} is not total: {e} (params {params:?})", self.name());
                }
            }
        }
    };
}

define_functions! {
    pointer {
        Inp "inp" [] "the input channel under the pointer; then the pointer moves forward one" => |p| (0, 1);
        Inpp "inpp" [] "the pointer moves back one; then the input channel under it" => |p| (-1, 0);
        Skip "skip" [i0] "the pointer moves forward 1 + i0 mod 6; then the input channel under it" => |p| (1 + p.i0.rem_euclid(6), 0);
    }
    pixel {
        // Arithmetic. Saturating 8-bit arithmetic is total.
        Add "add" 2 [] "a + b, saturated" => |a, b, out, p| { core::add(a, b, out, &core::no_array(), -1)?; }
        Subtract "subtract" 2 [] "a - b, saturated at 0" => |a, b, out, p| { core::subtract(a, b, out, &core::no_array(), -1)?; }
        AbsDiff "absdiff" 2 [] "|a - b|" => |a, b, out, p| { core::absdiff(a, b, out)?; }
        Multiply "multiply" 2 [] "a * b / 255" => |a, b, out, p| { core::multiply(a, b, out, 1.0 / 255.0, -1)?; }
        AddConst "add_const" 1 [real] "a + 255 * real (real in -1..1), saturated" => |a, b, out, p| { a.convert_to(out, -1, 1.0, (255.0 * p.real.clamp(-1.0, 1.0)).round())?; }
        MulConst "mul_const" 1 [real] "a * gain, gain = 2^(2 real) in 0.25..4, saturated" => |a, b, out, p| { a.convert_to(out, -1, p.gain(), 0.0)?; }
        Min "min" 2 [] "per-pixel minimum" => |a, b, out, p| { core::min(a, b, out)?; }
        Max "max" 2 [] "per-pixel maximum" => |a, b, out, p| { core::max(a, b, out)?; }
        Average "average" 2 [] "(a + b) / 2" => |a, b, out, p| { core::add_weighted(a, 0.5, b, 0.5, 0.0, out, -1)?; }
        Log "log" 1 [] "255 ln(1 + 255 x) / ln 256 with x = a / 255 (a lookup table)" => |a, b, out, p| { lut_map(a, out, |x| (1.0 + 255.0 * x).ln() / 256.0f64.ln())?; }
        Exp "exp" 1 [] "255 (e^x - 1) / (e - 1) with x = a / 255" => |a, b, out, p| { lut_map(a, out, |x| (x.exp() - 1.0) / (1.0f64.exp() - 1.0))?; }
        Sqrt "sqrt" 1 [] "255 sqrt(a / 255)" => |a, b, out, p| { lut_map(a, out, |x| x.sqrt())?; }
        Pow "pow" 1 [real] "255 (a / 255)^gamma, gamma = 2^(2 real) in 0.25..4" => |a, b, out, p| { let gamma = p.gain(); lut_map(a, out, |x| x.powf(gamma))?; }
        Invert "invert" 1 [] "255 - a" => |a, b, out, p| { core::bitwise_not(a, out, &core::no_array())?; }
        BitAnd "and" 2 [] "bitwise a AND b (the intersection of two masks)" => |a, b, out, p| { core::bitwise_and(a, b, out, &core::no_array())?; }
        BitOr "or" 2 [] "bitwise a OR b (the union of two masks)" => |a, b, out, p| { core::bitwise_or(a, b, out, &core::no_array())?; }
        // Filters. Kernel sizes come from i0 and are always odd and at least 3.
        Gaussian "gaussian" 1 [i0] "Gaussian blur, kernel 3 + 2 (i0 mod 7), sigma from the kernel (separable float kernel: twice as fast as OpenCV's fixed-point GaussianBlur here)" => |a, b, out, p| {
            let kernel = imgproc::get_gaussian_kernel(p.ksize(7), 0.0, core::CV_32F)?;
            imgproc::sep_filter_2d(a, out, -1, &kernel, &kernel, core::Point::new(-1, -1), 0.0, core::BORDER_REPLICATE)?;
        }
        Median "median" 1 [i0] "median blur, kernel 3 or 5 by i0 mod 2 (larger medians cost 10x more and add little)" => |a, b, out, p| { imgproc::median_blur(a, out, p.ksize(2))?; }
        BoxBlur "box" 1 [i0] "box (mean) blur, kernel 3 + 2 (i0 mod 7)" => |a, b, out, p| { let k = p.ksize(7); imgproc::blur(a, out, core::Size::new(k, k), core::Point::new(-1, -1), core::BORDER_REPLICATE)?; }
        Bilateral "bilateral" 1 [real, i0, i1] "bilateral filter, diameter 3 + 2 (i0 mod 2), sigma colour 5 + 150 unit, sigma space 1 + i1" => |a, b, out, p| { imgproc::bilateral_filter(a, out, p.ksize(2), 5.0 + 150.0 * p.unit(), 1.0 + p.i1.rem_euclid(16) as f64, core::BORDER_REPLICATE)?; }
        Unsharpen "unsharpen" 1 [real, i0] "a + amount (a - gaussian(a)), amount = 2 unit, kernel 3 + 2 (i0 mod 7)" => |a, b, out, p| {
            let k = p.ksize(7);
            let mut blurred = core::Mat::default();
            let kernel = imgproc::get_gaussian_kernel(k, 0.0, core::CV_32F)?;
            imgproc::sep_filter_2d(a, &mut blurred, -1, &kernel, &kernel, core::Point::new(-1, -1), 0.0, core::BORDER_REPLICATE)?;
            let amount = 2.0 * p.unit();
            core::add_weighted(a, 1.0 + amount, &blurred, -amount, 0.0, out, -1)?;
        }
        Laplacian "laplacian" 1 [real, i0] "|Laplacian| * gain / 4, aperture 1 + 2 (i0 mod 3)" => |a, b, out, p| {
            let mut wide = core::Mat::default();
            imgproc::laplacian(a, &mut wide, core::CV_32F, 1 + 2 * p.i0.rem_euclid(3), 1.0, 0.0, core::BORDER_REPLICATE)?;
            core::convert_scale_abs(&wide, out, p.gain() / 4.0, 0.0)?;
        }
        SobelX "sobel_x" 1 [real, i0] "|d/dx| * gain / 4, aperture 3 + 2 (i0 mod 3)" => |a, b, out, p| {
            let mut wide = core::Mat::default();
            imgproc::sobel(a, &mut wide, core::CV_32F, 1, 0, p.ksize(3), 1.0, 0.0, core::BORDER_REPLICATE)?;
            core::convert_scale_abs(&wide, out, p.gain() / 4.0, 0.0)?;
        }
        SobelY "sobel_y" 1 [real, i0] "|d/dy| * gain / 4, aperture 3 + 2 (i0 mod 3)" => |a, b, out, p| {
            let mut wide = core::Mat::default();
            imgproc::sobel(a, &mut wide, core::CV_32F, 0, 1, p.ksize(3), 1.0, 0.0, core::BORDER_REPLICATE)?;
            core::convert_scale_abs(&wide, out, p.gain() / 4.0, 0.0)?;
        }
        SobelMagnitude "sobel_mag" 1 [real] "gradient magnitude * gain / 4, 3x3 Sobel" => |a, b, out, p| {
            let (mut dx, mut dy, mut magnitude) = (core::Mat::default(), core::Mat::default(), core::Mat::default());
            imgproc::sobel(a, &mut dx, core::CV_32F, 1, 0, 3, 1.0, 0.0, core::BORDER_REPLICATE)?;
            imgproc::sobel(a, &mut dy, core::CV_32F, 0, 1, 3, 1.0, 0.0, core::BORDER_REPLICATE)?;
            core::magnitude(&dx, &dy, &mut magnitude)?;
            magnitude.convert_to(out, core::CV_8U, p.gain() / 4.0, 0.0)?;
        }
        Canny "canny" 1 [real, i1] "Canny edges, low threshold = level, high = low + 16 (1 + i1 mod 16)" => |a, b, out, p| {
            let low = p.level();
            imgproc::canny(a, out, low, low + 16.0 * (1 + p.i1.rem_euclid(16)) as f64, 3, false)?;
        }
        Gabor "gabor" 1 [real, i0, freq, orient] "|Gabor response|: kernel 3 + 2 (i0 mod 7), wavelength 2 + 14 freq, orientation pi orient, L1-normalised kernel, gain 2 gain" => |a, b, out, p| {
            let k = p.ksize(7);
            let kernel = imgproc::get_gabor_kernel(core::Size::new(k, k), k as f64 / 4.0, std::f64::consts::PI * p.orient.clamp(0.0, 1.0), 2.0 + 14.0 * p.freq.clamp(0.0, 1.0), 0.5, 0.0, core::CV_32F)?;
            let l1 = core::norm(&kernel, core::NORM_L1, &core::no_array())?;
            let mut normalised = core::Mat::default();
            kernel.convert_to(&mut normalised, -1, 1.0 / l1.max(1e-6), 0.0)?;
            // Filtering a float copy is four times faster than filtering 8-bit into float.
            let (mut x, mut response) = (core::Mat::default(), core::Mat::default());
            a.convert_to(&mut x, core::CV_32F, 1.0, 0.0)?;
            imgproc::filter_2d(&x, &mut response, core::CV_32F, &normalised, core::Point::new(-1, -1), 0.0, core::BORDER_REPLICATE)?;
            core::convert_scale_abs(&response, out, 2.0 * p.gain(), 0.0)?;
        }
        // Morphology. Structuring element: size 3 + 2 (i0 mod 5), shape rect/ellipse/cross by i1 mod 3.
        Erode "erode" 1 [i0, i1] "erosion" => |a, b, out, p| { morphology(a, out, imgproc::MORPH_ERODE, &structuring_element(p, 5)?)?; }
        Dilate "dilate" 1 [i0, i1] "dilation" => |a, b, out, p| { morphology(a, out, imgproc::MORPH_DILATE, &structuring_element(p, 5)?)?; }
        Open "open" 1 [i0, i1] "opening" => |a, b, out, p| { morphology(a, out, imgproc::MORPH_OPEN, &structuring_element(p, 5)?)?; }
        Close "close" 1 [i0, i1] "closing" => |a, b, out, p| { morphology(a, out, imgproc::MORPH_CLOSE, &structuring_element(p, 5)?)?; }
        MorphGradient "morph_gradient" 1 [i0, i1] "dilation - erosion" => |a, b, out, p| { morphology(a, out, imgproc::MORPH_GRADIENT, &structuring_element(p, 5)?)?; }
        TopHat "top_hat" 1 [i0, i1] "a - opening" => |a, b, out, p| { morphology(a, out, imgproc::MORPH_TOPHAT, &structuring_element(p, 5)?)?; }
        BlackHat "black_hat" 1 [i0, i1] "closing - a" => |a, b, out, p| { morphology(a, out, imgproc::MORPH_BLACKHAT, &structuring_element(p, 5)?)?; }
        // Thresholds: 255 where the test holds, else 0.
        Threshold "threshold" 1 [real] "a > level" => |a, b, out, p| { imgproc::threshold(a, out, p.level(), 255.0, imgproc::THRESH_BINARY)?; }
        ThresholdInv "threshold_inv" 1 [real] "a <= level" => |a, b, out, p| { imgproc::threshold(a, out, p.level(), 255.0, imgproc::THRESH_BINARY_INV)?; }
        Otsu "otsu" 1 [] "a > Otsu's level of a (the level that best splits this image's histogram in two)" => |a, b, out, p| { imgproc::threshold(a, out, 0.0, 255.0, imgproc::THRESH_BINARY | imgproc::THRESH_OTSU)?; }
        OtsuInv "otsu_inv" 1 [] "a <= Otsu's level of a" => |a, b, out, p| { imgproc::threshold(a, out, 0.0, 255.0, imgproc::THRESH_BINARY_INV | imgproc::THRESH_OTSU)?; }
        AdaptiveThreshold "adaptive_threshold" 1 [real, i0, i1] "a > local mean (i1 even) or Gaussian mean (odd) - 32 real, block 3 + 2 (i0 mod 15)" => |a, b, out, p| {
            let method = [imgproc::ADAPTIVE_THRESH_MEAN_C, imgproc::ADAPTIVE_THRESH_GAUSSIAN_C][p.pick(2) as usize];
            imgproc::adaptive_threshold(a, out, 255.0, method, imgproc::THRESH_BINARY, p.ksize(15), 32.0 * p.real.clamp(-1.0, 1.0))?;
        }
        InRange "in_range" 1 [real, i0, i1] "level <= a <= level + width - 1, width = 1 + 16 i0 + i1 (1..=256): a band of values, both edges exact" => |a, b, out, p| {
            let low = p.level();
            let high = low + (16 * p.i0.rem_euclid(16) + p.i1.rem_euclid(16)) as f64;
            core::in_range(a, &core::Mat::from_slice(&[low.min(255.0) as u8])?, &core::Mat::from_slice(&[high.min(255.0) as u8])?, out)?;
        }
        // Normalisation.
        Normalize "normalize" 1 [] "stretch min..max to 0..255 (a constant image gives 0)" => |a, b, out, p| { core::normalize(a, out, 0.0, 255.0, core::NORM_MINMAX, -1, &core::no_array())?; }
        EqualizeHist "equalize_hist" 1 [] "histogram equalisation" => |a, b, out, p| { imgproc::equalize_hist(a, out)?; }
        LocalNormalize "local_normalize" 1 [i0] "128 + 32 (a - local mean) / (local std + 1), window 5 + 4 (i0 mod 8)" => |a, b, out, p| {
            let k = 5 + 4 * p.i0.rem_euclid(8);
            let size = core::Size::new(k, k);
            let anchor = core::Point::new(-1, -1);
            let (mut x, mut x2, mut mean, mut mean2, mut mean_sq, mut var, mut std, mut centred, mut z) = (core::Mat::default(), core::Mat::default(), core::Mat::default(), core::Mat::default(), core::Mat::default(), core::Mat::default(), core::Mat::default(), core::Mat::default(), core::Mat::default());
            a.convert_to(&mut x, core::CV_32F, 1.0, 0.0)?;
            core::multiply(&x, &x, &mut x2, 1.0, -1)?;
            imgproc::blur(&x, &mut mean, size, anchor, core::BORDER_REPLICATE)?;
            imgproc::blur(&x2, &mut mean2, size, anchor, core::BORDER_REPLICATE)?;
            core::multiply(&mean, &mean, &mut mean_sq, 1.0, -1)?;
            core::subtract(&mean2, &mean_sq, &mut var, &core::no_array(), -1)?;
            // Rounding can make the variance slightly negative; clamp before the square root.
            let mut var_pos = core::Mat::default();
            imgproc::threshold(&var, &mut var_pos, 0.0, 0.0, imgproc::THRESH_TOZERO)?;
            core::sqrt(&var_pos, &mut std)?;
            let mut std1 = core::Mat::default();
            std.convert_to(&mut std1, -1, 1.0, 1.0)?;
            core::subtract(&x, &mean, &mut centred, &core::no_array(), -1)?;
            core::divide2(&centred, &std1, &mut z, 32.0, -1)?;
            z.convert_to(out, core::CV_8U, 1.0, 128.0)?;
        }
        // Shifts by 1 + i0 pixels (at most the image's extent less one), edges replicated.
        ShiftUp "shift_up" 1 [i0] "move the image up by 1 + i0 pixels" => |a, b, out, p| { shift(a, out, 0, -(1 + p.i0.rem_euclid(16)))?; }
        ShiftDown "shift_down" 1 [i0] "move the image down by 1 + i0 pixels" => |a, b, out, p| { shift(a, out, 0, 1 + p.i0.rem_euclid(16))?; }
        ShiftLeft "shift_left" 1 [i0] "move the image left by 1 + i0 pixels" => |a, b, out, p| { shift(a, out, -(1 + p.i0.rem_euclid(16)), 0)?; }
        ShiftRight "shift_right" 1 [i0] "move the image right by 1 + i0 pixels" => |a, b, out, p| { shift(a, out, 1 + p.i0.rem_euclid(16), 0)?; }
        Rescale "rescale" 1 [i0, i1] "shrink by 2 + i0 mod 7 (area), grow back (nearest if i1 even, else linear)" => |a, b, out, p| {
            let factor = 2 + p.i0.rem_euclid(7);
            let small_size = core::Size::new((a.cols() / factor).max(1), (a.rows() / factor).max(1));
            let mut small = core::Mat::default();
            imgproc::resize(a, &mut small, small_size, 0.0, 0.0, imgproc::INTER_AREA)?;
            let grow = [imgproc::INTER_NEAREST, imgproc::INTER_LINEAR][p.pick(2) as usize];
            imgproc::resize(&small, out, a.size()?, 0.0, 0.0, grow)?;
        }
        // Local statistics over square windows 3 + 2 (i0 mod 15), up to 31x31.
        LocalMin "local_min" 1 [i0] "minimum over a square window" => |a, b, out, p| { let k = p.ksize(15); let kernel = imgproc::get_structuring_element(imgproc::MORPH_RECT, core::Size::new(k, k), core::Point::new(-1, -1))?; morphology(a, out, imgproc::MORPH_ERODE, &kernel)?; }
        LocalMax "local_max" 1 [i0] "maximum over a square window" => |a, b, out, p| { let k = p.ksize(15); let kernel = imgproc::get_structuring_element(imgproc::MORPH_RECT, core::Size::new(k, k), core::Point::new(-1, -1))?; morphology(a, out, imgproc::MORPH_DILATE, &kernel)?; }
        LocalAverage "local_avg" 1 [i0] "mean over a square window" => |a, b, out, p| { let k = p.ksize(15); imgproc::blur(a, out, core::Size::new(k, k), core::Point::new(-1, -1), core::BORDER_REPLICATE)?; }
        Constant "const" 1 [real] "an image of a's size filled with level" => |a, b, out, p| { *out = core::Mat::new_size_with_default(a.size()?, core::CV_8UC1, core::Scalar::all(p.level()))?; }
    }
    shape {
        // Regions: the 8-connected regions of a > 127, each known by its outer outline. A kept
        // region keeps its holes, and whatever lies in them.
        FillHoles "fill_holes" 1 [] "the regions of a > 127 with their holes filled (the background that does not reach the image's border, 4-connected)" => |a, b, out, p| {
            let mut padded = core::Mat::default();
            core::copy_make_border(&foreground(a)?, &mut padded, 1, 1, 1, 1, core::BORDER_CONSTANT, core::Scalar::all(0.0))?;
            imgproc::flood_fill(&mut padded, core::Point::new(0, 0), core::Scalar::all(128.0), None, core::Scalar::all(0.0), core::Scalar::all(0.0), 4)?;
            let inside = padded.roi(core::Rect::new(1, 1, a.cols(), a.rows()))?;
            core::compare(&inside, &core::Scalar::all(128.0), out, core::CMP_NE)?;
        }
        Distance "distance" 1 [real] "each pixel of a > 127: its distance to the nearest pixel a <= 127 (L2, 3x3 mask) in pixels, times 4 gain, saturated" => |a, b, out, p| {
            let fg = foreground(a)?;
            let mut distance = core::Mat::default();
            imgproc::distance_transform(&fg, &mut distance, imgproc::DIST_L2, 3, core::CV_32F)?;
            distance.convert_to(out, core::CV_8U, 4.0 * p.gain(), 0.0)?;
        }
        KeepArea "keep_area" 1 [i0, i1] "keep the regions of a > 127 whose outline encloses lo..hi of the image's area, hi = 2^-(i1 mod 16), lo = hi 2^-(1 + i0 mod 16)" => |a, b, out, p| {
            let hi = (a.rows() * a.cols()) as f64 * 0.5f64.powi(p.i1.rem_euclid(16));
            let lo = hi * 0.5f64.powi(1 + p.i0.rem_euclid(16));
            keep_regions(a, out, 0, |c| { let area = imgproc::contour_area(c, false)?; Ok(area >= lo && area < hi) })?;
        }
        KeepRound "keep_round" 1 [real, i1] "keep the regions of a > 127 (not specks, outlines of under 8 pixels) whose circularity 4 pi area / perimeter^2 is at least unit (i1 even) or below it (odd)" => |a, b, out, p| {
            let (at_least, bound) = (p.i1.rem_euclid(2) == 0, p.unit());
            keep_regions(a, out, SPECK, |c| Ok((circularity(c)? >= bound) == at_least))?;
        }
        KeepAspect "keep_aspect" 1 [real, i1] "keep the regions of a > 127 (not specks) whose smallest enclosing rectangle's short side / long side is at least unit (i1 even) or below it (odd)" => |a, b, out, p| {
            let (at_least, bound) = (p.i1.rem_euclid(2) == 0, p.unit());
            keep_regions(a, out, SPECK, |c| Ok((aspect(c)? >= bound) == at_least))?;
        }
        KeepSolid "keep_solid" 1 [real, i1] "keep the regions of a > 127 (not specks) whose solidity (area / its convex hull's area) is at least unit (i1 even) or below it (odd)" => |a, b, out, p| {
            let (at_least, bound) = (p.i1.rem_euclid(2) == 0, p.unit());
            keep_regions(a, out, SPECK, |c| Ok((solidity(c)? >= bound) == at_least))?;
        }
        Largest "largest" 1 [] "keep the region of a > 127 whose outline encloses the most area (the first found of equals)" => |a, b, out, p| {
            keep_best(a, out, |c| imgproc::contour_area(c, false))?;
        }
        Central "central" 1 [] "keep the region of a > 127 whose outline's centre lies nearest the image's centre (the first found of equals)" => |a, b, out, p| {
            let (cx, cy) = ((a.cols() - 1) as f64 / 2.0, (a.rows() - 1) as f64 / 2.0);
            keep_best(a, out, |c| { let (x, y) = centre(c)?; Ok(-((x - cx).powi(2) + (y - cy).powi(2))) })?;
        }
        // Lines and circles, drawn as masks.
        HoughCircles "hough_circles" 1 [real, i0] "filled discs where the Hough gradient method finds circles in a, searched on a copy shrunk (area) to 48 pixels on its smaller side if larger: radius side / 16 to 1 + unit side / 2, accumulator threshold (1 + i0 mod 16) side / 32 (at least 4), Canny threshold 100, centres side / 5 apart (none on an image under 8 pixels a side)" => |a, b, out, p| {
            *out = core::Mat::new_size_with_default(a.size()?, core::CV_8UC1, core::Scalar::all(0.0))?;
            let full = a.rows().min(a.cols());
            if full >= 8 {
                let scale = (48.0 / full as f64).min(1.0);
                let mut small = core::Mat::default();
                let size = core::Size::new(((a.cols() as f64 * scale).round() as i32).max(1), ((a.rows() as f64 * scale).round() as i32).max(1));
                imgproc::resize(a, &mut small, size, 0.0, 0.0, imgproc::INTER_AREA)?;
                let side = small.rows().min(small.cols()) as f64;
                let mut circles = core::Vector::<core::Vec3f>::new();
                let votes = (side * (1 + p.i0.rem_euclid(16)) as f64 / 32.0).max(4.0);
                let radius = 1 + (p.unit() * side / 2.0).round() as i32;
                imgproc::hough_circles(&small, &mut circles, imgproc::HOUGH_GRADIENT, 1.0, side / 5.0, 100.0, votes, (side / 16.0) as i32, radius)?;
                for c in circles.iter() {
                    let centre = core::Point::new((c[0] as f64 / scale).round() as i32, (c[1] as f64 / scale).round() as i32);
                    imgproc::circle(out, centre, (c[2] as f64 / scale).round() as i32, core::Scalar::all(255.0), imgproc::FILLED, imgproc::LINE_8, 0)?;
                }
            }
        }
        HoughLines "hough_lines" 1 [real, i0, i1] "segments the probabilistic Hough transform finds among a's pixels > 127 (1 pixel, 1 degree; votes 10 + 5 (i0 mod 16), length at least unit times the smaller side, gaps up to 1 + i1 mod 16 pixels), drawn 3 pixels wide" => |a, b, out, p| {
            let fg = foreground(a)?;
            let mut lines = core::Vector::<core::Vec4i>::new();
            let length = p.unit() * a.rows().min(a.cols()) as f64;
            imgproc::hough_lines_p(&fg, &mut lines, 1.0, std::f64::consts::PI / 180.0, 10 + 5 * p.i0.rem_euclid(16), length, 1.0 + p.i1.rem_euclid(16) as f64)?;
            *out = core::Mat::new_size_with_default(a.size()?, core::CV_8UC1, core::Scalar::all(0.0))?;
            for l in lines.iter() {
                imgproc::line(out, core::Point::new(l[0], l[1]), core::Point::new(l[2], l[3]), core::Scalar::all(255.0), 3, imgproc::LINE_8, 0)?;
            }
        }
        // Regions grown from markers.
        Watershed "watershed" 2 [] "watershed over a from b's markers: each region of b > 127 seeds an object, b = 0 is background, and pixels 0 < b <= 127 go to whichever floods them first along a; the objects' pixels (never the image's border)" => |a, b, out, p| {
            let seeds = foreground(b)?;
            let mut labels = core::Mat::default();
            imgproc::connected_components(&seeds, &mut labels, 8, core::CV_32S)?;
            let mut markers = core::Mat::default();
            labels.convert_to(&mut markers, core::CV_32S, 1.0, 1.0)?;
            let mut marked = core::Mat::default();
            imgproc::threshold(b, &mut marked, 0.0, 255.0, imgproc::THRESH_BINARY)?;
            let mut unsure = core::Mat::default();
            core::bitwise_xor(&marked, &seeds, &mut unsure, &core::no_array())?;
            markers.set_to(&core::Scalar::all(0.0), &unsure)?;
            let mut colour = core::Mat::default();
            imgproc::cvt_color(a, &mut colour, imgproc::COLOR_GRAY2BGR, 0)?;
            imgproc::watershed(&colour, &mut markers)?;
            core::compare(&markers, &core::Scalar::all(2.0), out, core::CMP_GE)?;
        }
    }
}

impl Function {
    /// Looks a function up by its name.
    pub fn from_name(name: &str) -> Option<Function> {
        Function::ALL.iter().copied().find(|f| f.name() == name)
    }
}

impl serde::Serialize for Function {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl<'de> serde::Deserialize<'de> for Function {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let name = String::deserialize(d)?;
        Function::from_name(&name)
            .ok_or_else(|| serde::de::Error::custom(format!("unknown function `{name}`")))
    }
}
