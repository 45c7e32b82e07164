//! The kernels by name ([`Interp`]) and one plan type for all of them ([`Remapper`]): the
//! top of the remap module's data flow, which only dispatches to the point-sampling plans
//! ([`point`](super::point)) and the area plan ([`area`](super::area)); neither of those
//! imports this module.

use super::area::AreaPlan;
use super::image::{ImageMut, ImageRef};
use super::layout::InputLayout;
use super::lut::Lut;
use super::point::{BilinearF32Plan, FixedPlan, NearestPlan};
use super::RemapError;

/// The interpolation kernels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Interp {
    /// Nearest pixel: the pixel that contains the input position.
    Nearest,
    /// Bilinear from `f32` coordinates, weights computed per frame in `f32`.
    BilinearF32,
    /// Bilinear from precomputed source offsets and fixed-point fractions of `frac_bits`
    /// bits (1..=10), rounded once: OpenCV's `convertMaps` format uses 5.
    Fixed {
        /// Fraction bits of each coordinate.
        frac_bits: u32,
    },
    /// Area / receptive-field averaging over each output pixel's footprint, with
    /// precomputed 15-bit weights.
    Area,
}

impl Interp {
    /// The fixed-point kernel the driver uses by default: 10-bit fractions keep it within
    /// one grey level of `f32` bilinear.
    pub const FIXED: Interp = Interp::Fixed { frac_bits: 10 };
    /// Fixed point with OpenCV's precision (`INTER_BITS = 5`).
    pub const FIXED5: Interp = Interp::Fixed { frac_bits: 5 };

    /// Parse a command-line name: `nearest`, `bilinear` (f32), `fixed` (10 bits),
    /// `fixedN` (N bits), `area`.
    pub fn parse(name: &str) -> Option<Interp> {
        Some(match name {
            "nearest" => Interp::Nearest,
            "bilinear" | "bilinear-f32" => Interp::BilinearF32,
            "fixed" => Interp::FIXED,
            "area" | "rf" => Interp::Area,
            other => {
                let bits: u32 = other.strip_prefix("fixed")?.parse().ok()?;
                if !(1..=10).contains(&bits) {
                    return None;
                }
                Interp::Fixed { frac_bits: bits }
            }
        })
    }

    /// The name [`parse`](Self::parse) reads.
    pub fn name(self) -> String {
        match self {
            Interp::Nearest => "nearest".into(),
            Interp::BilinearF32 => "bilinear".into(),
            Interp::FIXED => "fixed".into(),
            Interp::Fixed { frac_bits } => format!("fixed{frac_bits}"),
            Interp::Area => "area".into(),
        }
    }
}

impl std::fmt::Display for Interp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.name())
    }
}

/// A LUT turned into a kernel's plan: build once, [`run`](Self::run) every frame.
#[derive(Debug, Clone)]
pub enum Remapper {
    /// Nearest pixel.
    Nearest(NearestPlan),
    /// Bilinear on `f32` coordinates.
    BilinearF32(BilinearF32Plan),
    /// Bilinear on precomputed fixed-point coordinates.
    Fixed(FixedPlan),
    /// Area / receptive-field averaging (boxed: the plan is much larger than the others).
    Area(Box<AreaPlan>),
}

impl Remapper {
    /// Build the plan of `interp` from `lut`, for frames of layout `input`. The area
    /// kernel supersamples each output pixel's footprint and so needs the map itself
    /// (`input_from_output`, the function the LUT was built from); the others use the LUT.
    pub fn new(
        lut: &Lut,
        input_from_output: &dyn Fn(f64, f64) -> Option<[f64; 2]>,
        interp: Interp,
        input: InputLayout,
        fill: [u8; 3],
    ) -> Result<Self, RemapError> {
        Ok(match interp {
            Interp::Nearest => Remapper::Nearest(NearestPlan::new(lut, input, fill)?),
            Interp::BilinearF32 => Remapper::BilinearF32(BilinearF32Plan::new(lut, input, fill)?),
            Interp::Fixed { frac_bits } => {
                Remapper::Fixed(FixedPlan::new(lut, input, frac_bits, fill)?)
            }
            Interp::Area => Remapper::Area(Box::new(AreaPlan::supersampled(
                lut,
                input_from_output,
                input,
                fill,
            )?)),
        })
    }

    /// Remap one frame into `dst` (the LUT's output size, the frame's pixel kind).
    pub fn run(&self, src: &ImageRef<'_>, dst: &mut ImageMut<'_>) -> Result<(), RemapError> {
        match self {
            Remapper::Nearest(p) => p.run(src, dst),
            Remapper::BilinearF32(p) => p.run(src, dst),
            Remapper::Fixed(p) => p.run(src, dst),
            Remapper::Area(p) => p.run(src, dst),
        }
    }

    /// Bytes of the plan one frame reads (the input frame and the output not counted).
    pub fn frame_bytes(&self) -> usize {
        match self {
            Remapper::Nearest(p) => p.frame_bytes(),
            Remapper::BilinearF32(p) => p.frame_bytes(),
            Remapper::Fixed(p) => p.frame_bytes(),
            Remapper::Area(p) => p.frame_bytes(),
        }
    }

    /// Read one word of every cache line of the plan's per-frame data, to bring it into
    /// the caches before a frame (a pipeline paced at 30 fps leaves 33 ms between two
    /// frames, enough for the plans to be evicted; `fovea bench pipeline` measures what a
    /// touch pass buys).
    /// Returns a value that depends on every read (so that they are not optimised away;
    /// its value means nothing).
    pub fn touch(&self) -> u32 {
        let acc = match self {
            Remapper::Nearest(p) => p.touch(),
            Remapper::BilinearF32(p) => p.touch(),
            Remapper::Fixed(p) => p.touch(),
            Remapper::Area(p) => p.touch(),
        };
        std::hint::black_box(acc)
    }

    /// Source reads per frame (taps), a measure of the per-frame cost.
    pub fn tap_count(&self) -> usize {
        let (w, h) = self.out_size();
        match self {
            Remapper::Nearest(_) => w * h,
            Remapper::BilinearF32(_) | Remapper::Fixed(_) => 4 * w * h,
            Remapper::Area(p) => p.tap_count(),
        }
    }

    /// Output size `(width, height)`.
    pub fn out_size(&self) -> (usize, usize) {
        match self {
            Remapper::Nearest(p) => p.out_size(),
            Remapper::BilinearF32(p) => p.out_size(),
            Remapper::Fixed(p) => p.out_size(),
            Remapper::Area(p) => p.out_size(),
        }
    }
}
