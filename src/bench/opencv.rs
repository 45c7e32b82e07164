//! `cv::remap` (Debian's OpenCV 4.6, through the `opencv` crate) on the same maps, input
//! and fill as our kernels, one thread (feature `opencv`).

use super::accuracy::{BenchError, CvRecord, Label};
use super::time_median;
use crate::remap::{Image, ImageRef, PixelKind};
use opencv::core::{self, Mat, Scalar, CV_16SC2, CV_32FC1, CV_8UC1, CV_8UC3};
use opencv::imgproc;
use opencv::prelude::*;

fn cv(e: opencv::Error) -> BenchError {
    BenchError::OpenCv(e.to_string())
}

fn dim(n: usize) -> Result<i32, BenchError> {
    i32::try_from(n).map_err(|_| BenchError::OpenCv(format!("size {n} does not fit a Mat")))
}

pub(super) fn mat_u8(
    rows: usize,
    cols: usize,
    kind: PixelKind,
    data: Option<&[u8]>,
) -> Result<Mat, BenchError> {
    let typ = match kind {
        PixelKind::Gray8 => CV_8UC1,
        PixelKind::Rgb8 => CV_8UC3,
    };
    let mut m = Mat::new_rows_cols_with_default(dim(rows)?, dim(cols)?, typ, Scalar::all(0.0))
        .map_err(cv)?;
    if let Some(d) = data {
        let bytes = m.data_bytes_mut().map_err(cv)?;
        let n = bytes.len().min(d.len());
        bytes[..n].copy_from_slice(&d[..n]);
    }
    Ok(m)
}

fn mat_f32(rows: usize, cols: usize, data: &[f32]) -> Result<Mat, BenchError> {
    let mut m = Mat::new_rows_cols_with_default(dim(rows)?, dim(cols)?, CV_32FC1, Scalar::all(0.0))
        .map_err(cv)?;
    let t = m.data_typed_mut::<f32>().map_err(cv)?;
    let n = t.len().min(data.len());
    t[..n].copy_from_slice(&data[..n]);
    Ok(m)
}

/// Nearest and bilinear on float maps and bilinear on `convertMaps` fixed-point maps.
pub(super) fn time_remap(
    label: &Label<'_>,
    src: &ImageRef<'_>,
    (mapx, mapy): (&[f32], &[f32]),
    fill: [u8; 3],
    ours_f32: &Image,
    min_time: f64,
) -> Result<Vec<CvRecord>, BenchError> {
    let (out_w, out_h) = (label.out_w, label.out_h);
    core::set_num_threads(1).map_err(cv)?;
    let version = format!(
        "{} (C++, opencv crate)",
        core::get_version_string().map_err(cv)?
    );
    let kind = src.kind();
    let input = mat_u8(src.height(), src.width(), kind, Some(src.data()))?;
    let (mx, my) = (mat_f32(out_h, out_w, mapx)?, mat_f32(out_h, out_w, mapy)?);
    let (mut fx1, mut fx2) = (Mat::default(), Mat::default());
    imgproc::convert_maps(&mx, &my, &mut fx1, &mut fx2, CV_16SC2, false).map_err(cv)?;
    let border = Scalar::new(
        f64::from(fill[0]),
        f64::from(fill[1]),
        f64::from(fill[2]),
        0.0,
    );
    let mut dst = mat_u8(out_h, out_w, kind, None)?;
    let out_px = (out_w * out_h) as f64;
    let mut out = Vec::new();
    let cases: [(&str, &Mat, &Mat, i32); 3] = [
        ("nearest (float maps)", &mx, &my, imgproc::INTER_NEAREST),
        ("bilinear (float maps)", &mx, &my, imgproc::INTER_LINEAR),
        (
            "bilinear (convertMaps fixed)",
            &fx1,
            &fx2,
            imgproc::INTER_LINEAR,
        ),
    ];
    for (name, m1, m2, interp) in cases {
        let secs = time_median(min_time, || {
            imgproc::remap(
                &input,
                &mut dst,
                m1,
                m2,
                interp,
                core::BORDER_CONSTANT,
                border,
            )
            .map_err(cv)
        })?;
        let max_vs_ours_f32 = if interp == imgproc::INTER_LINEAR {
            let theirs = dst.data_bytes().map_err(cv)?;
            theirs
                .iter()
                .zip(ours_f32.data.iter())
                .map(|(a, b)| a.abs_diff(*b))
                .max()
        } else {
            None
        };
        out.push(CvRecord {
            size: label.size.into(),
            kind,
            view: label.view.into(),
            opencv: version.clone(),
            kernel: name.to_string(),
            median_ms: secs * 1e3,
            ns_per_px: secs * 1e9 / out_px,
            max_vs_ours_f32,
        });
    }
    Ok(out)
}

/// OpenCV's `findChessboardCornersSB` (flags NORMALIZE_IMAGE | EXHAUSTIVE | ACCURACY) on a
/// Gray8 image, then `cornerSubPix` (window 11×11, no dead zone, 30 iterations or 0.001 px)
/// when `subpix`; the corners in OpenCV's order, moved to the crate's image frame (+0.5).
/// `Ok(None)` when OpenCV finds no board.
pub(super) fn find_chessboard(
    gray: &[u8],
    width: usize,
    height: usize,
    (cols, rows): (u32, u32),
    subpix: bool,
) -> Result<Option<Vec<glam::DVec2>>, String> {
    use opencv::calib3d;
    use opencv::core::{Point2f, Size, Vector};
    let err = |e: opencv::Error| e.to_string();
    let input = mat_u8(height, width, PixelKind::Gray8, Some(gray)).map_err(|e| e.to_string())?;
    let size = Size::new(cols as i32, rows as i32);
    let mut corners: Vector<Point2f> = Vector::new();
    let flags = calib3d::CALIB_CB_NORMALIZE_IMAGE
        | calib3d::CALIB_CB_EXHAUSTIVE
        | calib3d::CALIB_CB_ACCURACY;
    let found =
        calib3d::find_chessboard_corners_sb(&input, size, &mut corners, flags).map_err(err)?;
    if !found || corners.len() != (cols * rows) as usize {
        return Ok(None);
    }
    if subpix {
        corner_sub_pix(&input, &mut corners)?;
    }
    Ok(Some(
        corners
            .iter()
            .map(|p| glam::DVec2::new(f64::from(p.x) + 0.5, f64::from(p.y) + 0.5))
            .collect(),
    ))
}

/// `cornerSubPix` as OpenCV's samples and both benchmarks run it: an 11×11 window, no dead
/// zone, 30 iterations or 0.001 px.
pub(super) fn corner_sub_pix(
    input: &Mat,
    corners: &mut opencv::core::Vector<opencv::core::Point2f>,
) -> Result<(), String> {
    use opencv::core::{Size, TermCriteria};
    let criteria = TermCriteria::new(core::TermCriteria_COUNT + core::TermCriteria_EPS, 30, 0.001)
        .map_err(|e| e.to_string())?;
    imgproc::corner_sub_pix(input, corners, Size::new(5, 5), Size::new(-1, -1), criteria)
        .map_err(|e| e.to_string())
}
