//! Camera intrinsics in the files users already have: OpenCV FileStorage YAML with
//! `camera_matrix` and `distortion_coefficients`, as OpenCV's own tools write them.

use std::path::Path;

use opencv::core::{FileStorage, FileStorageTrait, Mat, MatTraitConst};

#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    pub width: u32,
    pub height: u32,
    /// fx, fy, cx, cy in pixels.
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// OpenCV's order: k1, k2, p1, p2, k3 (and more if the file has them).
    pub dist: Vec<f64>,
    /// How long a rolling shutter takes to read its rows out, first to last, milliseconds
    /// (the file's optional `readout_ms`; 0, a global shutter). The pose stage then solves
    /// each frame's corners at their rows' instants ([`crate::vision::rolling`]).
    pub readout_ms: f64,
}

impl Camera {
    pub fn load(path: &Path) -> Result<Camera, String> {
        if !path.is_file() {
            return Err(format!("{}: camera file not found", path.display()));
        }
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        Camera::parse(&path.display().to_string(), &text)
    }

    /// A camera from the text of an OpenCV FileStorage YAML file (or a ROS camera_info
    /// one); `name` names it in errors. See [`crate::vision::opencv_yaml`] for why posewatch reads
    /// these itself.
    pub fn parse(name: &str, text: &str) -> Result<Camera, String> {
        use crate::vision::opencv_yaml::Value;
        let doc = crate::vision::opencv_yaml::parse(name, text)?;
        let mat = |key: &str| -> Result<(usize, usize, &[f64], usize), String> {
            match doc.get(key) {
                None => Err(format!(
                    "{name}: missing field `{key}` (expected an OpenCV matrix, as cv2.FileStorage writes it)"
                )),
                Some((Value::Matrix { rows, cols, data }, line)) => Ok((*rows, *cols, data, *line)),
                Some((_, line)) => {
                    Err(format!("{name}:{line}: field `{key}` is not a matrix (expected rows, cols and data)"))
                }
            }
        };
        let int = |key: &str| -> Result<u32, String> {
            match doc.get(key) {
                None => Err(format!("{name}: missing field `{key}` (expected the image size in pixels)")),
                Some((Value::Scalar(v), line)) => v.parse::<u32>().ok().filter(|v| *v > 0).ok_or_else(|| {
                    format!("{name}:{line}: field `{key}` is `{v}`: expected a positive number of pixels")
                }),
                Some((_, line)) => Err(format!("{name}:{line}: field `{key}` is not a number")),
            }
        };
        let (rows, cols, k, line) = mat("camera_matrix")?;
        if rows != 3 || cols != 3 {
            return Err(format!("{name}:{line}: camera_matrix is {rows}x{cols}: expected 3x3"));
        }
        let (rows, cols, dist, line) = mat("distortion_coefficients")?;
        if ![4, 5, 8, 12, 14].contains(&dist.len()) || rows != 1 && cols != 1 {
            return Err(format!(
                "{name}:{line}: distortion_coefficients is {rows}x{cols}: expected 1xN or Nx1 with N 4, 5, 8, 12 or 14"
            ));
        }
        let readout_ms = match doc.get("readout_ms") {
            None => 0.0,
            Some((Value::Scalar(v), line)) => v
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite() && (0.0..1000.0).contains(v))
                .ok_or_else(|| format!("{name}:{line}: field `readout_ms` is `{v}`: expected a rolling shutter's readout of 0 to 1000 milliseconds"))?,
            Some((_, line)) => return Err(format!("{name}:{line}: field `readout_ms` is not a number")),
        };
        let camera = Camera {
            width: int("image_width")?,
            height: int("image_height")?,
            fx: k[0],
            fy: k[4],
            cx: k[2],
            cy: k[5],
            dist: dist.to_vec(),
            readout_ms,
        };
        if !(camera.fx > 0.0 && camera.fy > 0.0 && k.iter().chain(dist).all(|v| v.is_finite())) {
            return Err(format!("{name}: camera_matrix has focal lengths {} and {}: expected positive pixels, and finite numbers throughout", camera.fx, camera.fy));
        }
        Ok(camera)
    }

    pub fn save(&self, path: &Path) -> Result<(), String> {
        let name = path.display();
        let err = |e: opencv::Error| format!("{name}: cannot write camera file: {}", e.message);
        let mut fs =
            FileStorage::new(path.to_string_lossy().as_ref(), opencv::core::FileStorage_WRITE, "").map_err(err)?;
        self.write(&mut fs).map_err(err)?;
        fs.release().map_err(err)
    }

    /// The fields [`Camera::load`] reads, into an open FileStorage (others may follow).
    pub fn write(&self, fs: &mut FileStorage) -> opencv::Result<()> {
        fs.write_i32("image_width", self.width as i32)?;
        fs.write_i32("image_height", self.height as i32)?;
        fs.write_mat("camera_matrix", &self.matrix())?;
        fs.write_mat("distortion_coefficients", &self.dist_mat())?;
        if self.readout_ms > 0.0 {
            fs.write_f64("readout_ms", self.readout_ms)?;
        }
        Ok(())
    }

    /// The pixel at which a point in camera coordinates (m) appears, through OpenCV's lens
    /// model (radial k1–k6, tangential p1 p2, thin prism s1–s4), for the numerics that run
    /// millions of projections and cannot afford a Mat per call. Points behind the camera
    /// give None.
    pub fn project(&self, p: &nalgebra::Vector3<f64>) -> Option<[f64; 2]> {
        if p.z <= 0.0 {
            return None;
        }
        let d = |i: usize| self.dist.get(i).copied().unwrap_or(0.0);
        let (x, y) = (p.x / p.z, p.y / p.z);
        let r2 = x * x + y * y;
        let radial = (1.0 + r2 * (d(0) + r2 * (d(1) + r2 * d(4)))) / (1.0 + r2 * (d(5) + r2 * (d(6) + r2 * d(7))));
        let xd = x * radial + 2.0 * d(2) * x * y + d(3) * (r2 + 2.0 * x * x) + r2 * (d(8) + r2 * d(9));
        let yd = y * radial + d(2) * (r2 + 2.0 * y * y) + 2.0 * d(3) * x * y + r2 * (d(10) + r2 * d(11));
        Some([self.fx * xd + self.cx, self.fy * yd + self.cy])
    }

    /// Whether [`Camera::project`] models this lens: all but the tilted-sensor terms (the
    /// 13th and 14th coefficients) must be zero for it to be exact.
    pub fn projectable(&self) -> Result<(), String> {
        match self.dist.get(12..) {
            Some(tilt) if tilt.iter().any(|v| *v != 0.0) => Err(format!("distortion has a tilted-sensor model (τx, τy = {:?}), which posewatch's own projection does not support", tilt)),
            _ => Ok(()),
        }
    }

    /// K as a 3×3 CV_64F matrix.
    pub fn matrix(&self) -> Mat {
        Mat::from_slice_2d(&[[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])
            .expect("3x3 from constants")
    }

    /// The distortion coefficients as a 1×N CV_64F matrix.
    pub fn dist_mat(&self) -> Mat {
        Mat::from_slice(&self.dist).expect("1xN from a slice").try_clone().expect("clone of a small matrix")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::{Point2d, Point3d, Vector};

    /// Our projection is OpenCV's: against cv::projectPoints on the same points, with 5, 8
    /// and 12 distortion coefficients, to 1e-9 px (double precision on both sides).
    #[test]
    fn projection_matches_opencv() {
        for dist in [
            vec![-0.3, 0.12, 0.001, -0.002, -0.02],
            vec![-0.3, 0.12, 0.001, -0.002, -0.02, 0.05, -0.01, 0.002],
            vec![-0.3, 0.12, 0.001, -0.002, -0.02, 0.05, -0.01, 0.002, 0.001, -0.0005, 0.0007, 0.0002],
        ] {
            let c =
                Camera { width: 640, height: 480, fx: 610.0, fy: 605.0, cx: 321.0, cy: 239.0, dist, readout_ms: 0.0 };
            let pts: Vec<nalgebra::Vector3<f64>> = (0..50)
                .map(|k| {
                    nalgebra::Vector3::new(
                        0.03 * (k as f64 - 25.0),
                        0.02 * ((k * 7 % 50) as f64 - 25.0),
                        1.0 + 0.05 * k as f64,
                    )
                })
                .collect();
            let object: Vector<Point3d> = pts.iter().map(|p| Point3d::new(p.x, p.y, p.z)).collect();
            let mut image = Vector::<Point2d>::new();
            let zero = Mat::from_slice(&[0.0f64; 3]).unwrap();
            opencv::calib3d::project_points(
                &object,
                &zero,
                &zero,
                &c.matrix(),
                &c.dist_mat(),
                &mut image,
                &mut opencv::core::no_array(),
                0.0,
            )
            .unwrap();
            for (p, q) in pts.iter().zip(image.iter()) {
                let u = c.project(p).unwrap();
                assert!((u[0] - q.x).abs() < 1e-9 && (u[1] - q.y).abs() < 1e-9, "{u:?} against OpenCV's {q:?}");
            }
        }
    }

    /// A rolling shutter's readout is read from the file, kept through a save, and refused
    /// at its line when it is no readout.
    #[test]
    fn a_camera_file_carries_its_readout() {
        let base = "%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 500., 0., 320., 0., 500., 240., 0., 0., 1. ]\ndistortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: [ 0., 0., 0., 0., 0. ]\n";
        assert_eq!(Camera::parse("c.yml", base).unwrap().readout_ms, 0.0);
        let c = Camera::parse("c.yml", &format!("{base}readout_ms: 25.\n")).unwrap();
        assert_eq!(c.readout_ms, 25.0);
        let path = std::env::temp_dir().join(format!("posewatch-camera-readout-{}.yml", std::process::id()));
        c.save(&path).unwrap();
        let back = Camera::load(&path);
        std::fs::remove_file(&path).unwrap();
        assert_eq!(back.unwrap(), c);
        let err = Camera::parse("c.yml", &format!("{base}readout_ms: -3\n")).unwrap_err();
        assert_eq!(
            err,
            "c.yml:15: field `readout_ms` is `-3`: expected a rolling shutter's readout of 0 to 1000 milliseconds"
        );
    }
}
