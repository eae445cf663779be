//! The recording reader: the directory layout of `docs/RECORDING.md` (format version 1).
//!
//! [`Recording::open`] reads and checks `meta.json` and `trajectory.csv`; frames, RGB-D depth
//! images and the sensor files are read on demand. The rest of sflm reads recordings only
//! through this type.
//!
//! Only the keys the bench uses are read; unknown keys are ignored, so a later writer may add
//! some. A sensor whose `meta.json` entry is `null` is reported as absent (`None`), not as an
//! error, until its data is asked for.

use std::fs;
use std::path::{Path, PathBuf};

use image::{GrayImage, ImageBuffer, Luma, RgbImage};

use super::csv::read_csv;
use super::error::RecordingError;
use super::meta::{Meta, TruthMeta};
use super::trajectory::{self, TrajectorySample};
use crate::wall::{DepthWall, WallGeometry, WallMap};

/// One row of `ir_barrier.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct IrSample {
    /// Time, seconds.
    pub t_s: f64,
    /// Vehicle position, metres.
    pub x_m: f64,
    /// Per receiver (order of [`IrMeta::heights_m`](super::IrMeta::heights_m)): true when the line of sight is blocked.
    pub blocked: Vec<bool>,
}

/// One row of `lidar.csv`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LidarSample {
    /// Time, seconds.
    pub t_s: f64,
    /// Vehicle position, metres.
    pub x_m: f64,
    /// Beam angle, degrees: 0 towards the wall (+z), 90 up.
    pub angle_deg: f64,
    /// Range, metres; 0 = no valid return.
    pub range_m: f64,
}

/// An open recording directory.
#[derive(Debug, Clone)]
pub struct Recording {
    dir: PathBuf,
    meta: Meta,
    trajectory: Vec<TrajectorySample>,
}

impl Recording {
    /// Opens the recording in `dir`: reads and checks `meta.json` and `trajectory.csv` (one row
    /// per frame, times and positions non-decreasing).
    pub fn open(dir: impl AsRef<Path>) -> Result<Self, RecordingError> {
        let dir = dir.as_ref().to_path_buf();
        let meta_path = dir.join("meta.json");
        let text = fs::read_to_string(&meta_path).map_err(|source| RecordingError::Io {
            path: meta_path.clone(),
            source,
        })?;
        let meta = Meta::read(&meta_path, &text)?;
        let traj_path = dir.join("trajectory.csv");
        let (header, rows) = read_csv(&traj_path, &["t_s", "x_m", "speed_mps"])?;
        if rows.len() != meta.frames {
            return Err(RecordingError::Csv {
                path: traj_path,
                line: rows.len() + 1,
                message: format!("{} rows, but meta.json says {} frames", rows.len(), meta.frames),
            });
        }
        let trajectory = trajectory::from_rows(&traj_path, &header, &rows)?;
        Ok(Self { dir, meta, trajectory })
    }

    /// The recording's directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The keys of `meta.json`.
    pub fn meta(&self) -> &Meta {
        &self.meta
    }

    /// One pose per frame.
    pub fn trajectory(&self) -> &[TrajectorySample] {
        &self.trajectory
    }

    /// Number of frames.
    pub fn frames(&self) -> usize {
        self.meta.frames
    }

    fn frame_path(&self, folder: &str, index: usize) -> Result<PathBuf, RecordingError> {
        if index >= self.meta.frames {
            return Err(RecordingError::FrameIndex {
                index,
                frames: self.meta.frames,
            });
        }
        Ok(self.dir.join(folder).join(format!("{index:05}.png")))
    }

    fn check_size(&self, path: &Path, w: u32, h: u32) -> Result<(), RecordingError> {
        let (ew, eh) = (self.meta.camera.width_px as u32, self.meta.camera.height_px as u32);
        if (w, h) != (ew, eh) {
            return Err(RecordingError::ImageSize {
                path: path.to_path_buf(),
                width: w,
                height: h,
                expected_width: ew,
                expected_height: eh,
            });
        }
        Ok(())
    }

    fn decode(path: &Path) -> Result<image::DynamicImage, RecordingError> {
        image::open(path).map_err(|source| match source {
            image::ImageError::IoError(source) => RecordingError::Io {
                path: path.to_path_buf(),
                source,
            },
            source => RecordingError::Image {
                path: path.to_path_buf(),
                source,
            },
        })
    }

    /// Frame `index` (`frames/{index:05}.png`), RGB.
    pub fn frame(&self, index: usize) -> Result<RgbImage, RecordingError> {
        let path = self.frame_path("frames", index)?;
        let img = Self::decode(&path)?.into_rgb8();
        self.check_size(&path, img.width(), img.height())?;
        Ok(img)
    }

    /// The leaf truth of frame `index` (`gt/{index:05}.png`): 255 where the pixel sees a leaf of
    /// the near row, 0 elsewhere.
    pub fn leaf_mask(&self, index: usize) -> Result<image::GrayImage, RecordingError> {
        let path = self.frame_path("gt", index)?;
        let img = Self::decode(&path)?.into_luma8();
        self.check_size(&path, img.width(), img.height())?;
        Ok(img)
    }

    /// The RGB-D depth of frame `index` (`rgbd/{index:05}.png`), millimetres, 0 = no value.
    pub fn rgbd_depth(&self, index: usize) -> Result<ImageBuffer<Luma<u16>, Vec<u16>>, RecordingError> {
        let Some(rgbd) = &self.meta.sensors.rgbd else {
            return Err(self.absent("sensors.rgbd"));
        };
        let path = self.frame_path(&rgbd.folder, index)?;
        let img = Self::decode_mm(&path)?;
        self.check_size(&path, img.width(), img.height())?;
        Ok(img)
    }

    /// A 16-bit grey image of millimetres; any other pixel type is refused.
    fn decode_mm(path: &Path) -> Result<ImageBuffer<Luma<u16>, Vec<u16>>, RecordingError> {
        let img = Self::decode(path)?;
        if !matches!(img.color(), image::ColorType::L16) {
            return Err(RecordingError::BadValue {
                path: path.to_path_buf(),
                key: "pixel type".into(),
                value: format!("{:?}", img.color()),
                expected: "16-bit grey (L16), millimetres".into(),
            });
        }
        Ok(img.into_luma16())
    }

    fn absent(&self, key: &'static str) -> RecordingError {
        RecordingError::Absent {
            path: self.dir.join("meta.json"),
            key,
        }
    }

    /// The IR barrier's samples (`ir_barrier.csv`), one column per receiver of
    /// [`IrMeta::heights_m`](super::IrMeta::heights_m).
    pub fn ir_samples(&self) -> Result<Vec<IrSample>, RecordingError> {
        let Some(ir) = &self.meta.sensors.ir_barrier else {
            return Err(self.absent("sensors.ir_barrier"));
        };
        let path = self.dir.join("ir_barrier.csv");
        let (header, rows) = read_csv(&path, &["t_s", "x_m"])?;
        if header.len() != 2 + ir.heights_m.len() {
            return Err(RecordingError::Csv {
                path,
                line: 1,
                message: format!(
                    "{} receiver columns, but meta.json → sensors.ir_barrier.heights_m has {}",
                    header.len() - 2,
                    ir.heights_m.len()
                ),
            });
        }
        let mut out = Vec::with_capacity(rows.len());
        for (i, r) in rows.into_iter().enumerate() {
            let mut blocked = Vec::with_capacity(r.len() - 2);
            for (name, &v) in header[2..].iter().zip(&r[2..]) {
                if v != 0.0 && v != 1.0 {
                    return Err(RecordingError::Csv {
                        path,
                        line: i + 2,
                        message: format!("column {name}: {v} is neither 0 (free) nor 1 (blocked)"),
                    });
                }
                blocked.push(v == 1.0);
            }
            out.push(IrSample {
                t_s: r[0],
                x_m: r[1],
                blocked,
            });
        }
        Ok(out)
    }

    /// The LIDAR's samples (`lidar.csv`).
    pub fn lidar_samples(&self) -> Result<Vec<LidarSample>, RecordingError> {
        if self.meta.sensors.lidar.is_none() {
            return Err(self.absent("sensors.lidar"));
        }
        let path = self.dir.join("lidar.csv");
        let (header, rows) = read_csv(&path, &["t_s", "x_m", "angle_deg", "range_m"])?;
        if header.len() != 4 {
            return Err(RecordingError::Csv {
                path,
                line: 1,
                message: format!("{} columns, expected 4 (t_s,x_m,angle_deg,range_m)", header.len()),
            });
        }
        let mut out = Vec::with_capacity(rows.len());
        for (i, r) in rows.into_iter().enumerate() {
            if r[3] < 0.0 {
                return Err(RecordingError::Csv {
                    path,
                    line: i + 2,
                    message: format!("range_m {} is negative (expected >= 0; 0 = no return)", r[3]),
                });
            }
            out.push(LidarSample {
                t_s: r[0],
                x_m: r[1],
                angle_deg: r[2],
                range_m: r[3],
            });
        }
        Ok(out)
    }

    /// The exact wall ground truth (`gt_wall.png`, 255 leaf), in the geometry of
    /// `meta.json → truth`.
    pub fn gt_wall(&self) -> Result<WallMap, RecordingError> {
        let truth = self.truth()?;
        let path = self.dir.join(&truth.wall_png);
        let img: GrayImage = Self::decode(&path)?.into_luma8();
        let geometry = self.truth_geometry(truth, path, img.width(), img.height())?;
        WallMap::from_gray(geometry, &img).map_err(|e| self.bad_truth(e))
    }

    /// The depth of the nearest surface on the wall map's cells (`gt_depth_wall.png`, 16-bit
    /// millimetres, 0 nothing), in the geometry of `meta.json → truth`; `None` for a recording
    /// written before it was (`truth.depth_wall_png` absent).
    pub fn gt_depth_wall(&self) -> Result<Option<DepthWall>, RecordingError> {
        let truth = self.truth()?;
        let Some(file) = &truth.depth_wall_png else {
            return Ok(None);
        };
        let path = self.dir.join(file);
        let img = Self::decode_mm(&path)?;
        let geometry = self.truth_geometry(truth, path, img.width(), img.height())?;
        DepthWall::from_gray16(geometry, &img)
            .map(Some)
            .map_err(|e| self.bad_truth(e))
    }

    fn truth(&self) -> Result<&TruthMeta, RecordingError> {
        self.meta.truth.as_ref().ok_or_else(|| self.absent("truth"))
    }

    /// The geometry of `meta.json → truth`, once the image at `path` is found to be its size.
    fn truth_geometry(
        &self,
        truth: &TruthMeta,
        path: PathBuf,
        width: u32,
        height: u32,
    ) -> Result<WallGeometry, RecordingError> {
        if (width as usize, height as usize) != (truth.width, truth.height) {
            return Err(RecordingError::ImageSize {
                path,
                width,
                height,
                expected_width: truth.width as u32,
                expected_height: truth.height as u32,
            });
        }
        truth.geometry().map_err(|e| self.bad_truth(e))
    }

    fn bad_truth(&self, e: crate::SimError) -> RecordingError {
        RecordingError::BadValue {
            path: self.dir.join("meta.json"),
            key: "truth".into(),
            value: e.to_string(),
            expected: "a valid wall geometry".into(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::meta_json;
    use sflm_core::Direction;

    fn write(dir: &Path, name: &str, text: &str) {
        fs::write(dir.join(name), text).unwrap();
    }

    fn minimal(dir: &Path) {
        write(dir, "meta.json", &meta_json(2));
        write(
            dir,
            "trajectory.csv",
            "t_s,x_m,speed_mps,encoder_ticks\n0,0,0.5,0\n0.1,0.05,0.5,100\n",
        );
    }

    #[test]
    fn opens_a_minimal_recording() {
        let tmp = tempfile::tempdir().unwrap();
        minimal(tmp.path());
        let rec = Recording::open(tmp.path()).unwrap();
        assert_eq!(rec.frames(), 2);
        assert_eq!(rec.meta().scene.direction, Direction::Rightward);
        assert_eq!(rec.meta().camera.image_x_sign, -1.0);
        assert_eq!(rec.trajectory()[1].x_m, 0.05);
        assert_eq!(
            rec.meta().sensors.ir_barrier.as_ref().unwrap().heights_m,
            vec![0.5, 1.0]
        );
        write(tmp.path(), "ir_barrier.csv", "t_s,x_m,r1,r2\n0,0,1,0\n");
        assert_eq!(rec.ir_samples().unwrap()[0].blocked, vec![true, false]);
        write(tmp.path(), "lidar.csv", "t_s,x_m,angle_deg,range_m\n0,0,0.0,1.0\n");
        assert_eq!(rec.lidar_samples().unwrap()[0].range_m, 1.0);
    }

    #[test]
    fn errors_name_the_file_and_the_fault() {
        let tmp = tempfile::tempdir().unwrap();
        let err = Recording::open(tmp.path()).unwrap_err().to_string();
        assert!(err.contains("meta.json"), "{err}");
        write(
            tmp.path(),
            "meta.json",
            &meta_json(2).replace("\"focal_px\":100.0", "\"focal_px\":-1"),
        );
        let err = Recording::open(tmp.path()).unwrap_err().to_string();
        assert!(err.contains("camera.focal_px") && err.contains("-1"), "{err}");
        write(
            tmp.path(),
            "meta.json",
            &meta_json(2).replace("\"fps\":10.0", "\"frame_rate\":10.0"),
        );
        let err = Recording::open(tmp.path()).unwrap_err().to_string();
        assert!(err.contains("missing key camera.fps"), "{err}");
        minimal(tmp.path());
        write(
            tmp.path(),
            "trajectory.csv",
            "t_s,x_m,speed_mps,encoder_ticks\n0,0,0.5,0\n0.1,abc,0.5,1\n",
        );
        let err = Recording::open(tmp.path()).unwrap_err().to_string();
        assert!(err.contains("trajectory.csv line 3") && err.contains("x_m"), "{err}");
        write(
            tmp.path(),
            "trajectory.csv",
            "t_s,x_m,speed_mps,encoder_ticks\n0,0,0.5,0\n",
        );
        let err = Recording::open(tmp.path()).unwrap_err().to_string();
        assert!(err.contains("1 rows, but meta.json says 2 frames"), "{err}");
        minimal(tmp.path());
        let rec = Recording::open(tmp.path()).unwrap();
        write(tmp.path(), "ir_barrier.csv", "t_s,x_m,r1,r2\n0,0,2,0\n");
        let err = rec.ir_samples().unwrap_err().to_string();
        assert!(err.contains("ir_barrier.csv line 2") && err.contains("r1"), "{err}");
        let err = rec.frame(5).unwrap_err().to_string();
        assert!(err.contains("frame 5 does not exist"), "{err}");
        let err = rec.frame(0).unwrap_err().to_string();
        assert!(err.contains("00000.png"), "{err}");
        let err = rec.gt_wall().unwrap_err().to_string();
        assert!(err.contains("gt_wall.png"), "{err}");
        // A recording from before the depth map has none, which is no error.
        assert_eq!(rec.gt_depth_wall().unwrap(), None);
        let meta = meta_json(2).replace(r#""wall_png""#, r#""depth_wall_png":"gt_depth_wall.png","wall_png""#);
        write(tmp.path(), "meta.json", &meta);
        let rec = Recording::open(tmp.path()).unwrap();
        let err = rec.gt_depth_wall().unwrap_err().to_string();
        assert!(err.contains("gt_depth_wall.png"), "{err}");
        // An 8-bit map is not depth.
        GrayImage::new(150, 150)
            .save(tmp.path().join("gt_depth_wall.png"))
            .unwrap();
        let err = rec.gt_depth_wall().unwrap_err().to_string();
        assert!(err.contains("16-bit grey"), "{err}");
        ImageBuffer::<Luma<u16>, _>::from_pixel(150, 149, Luma([1000u16]))
            .save(tmp.path().join("gt_depth_wall.png"))
            .unwrap();
        assert!(matches!(
            rec.gt_depth_wall(),
            Err(RecordingError::ImageSize { height: 149, .. })
        ));
        ImageBuffer::<Luma<u16>, _>::from_pixel(150, 150, Luma([1000u16]))
            .save(tmp.path().join("gt_depth_wall.png"))
            .unwrap();
        let depth = rec.gt_depth_wall().unwrap().unwrap();
        assert_eq!(depth.in_band(0.9, 1.1).unwrap().leaf_count(), 150 * 150);
    }

    #[test]
    fn a_wrong_type_names_its_key_and_unknown_keys_are_ignored() {
        let tmp = tempfile::tempdir().unwrap();
        minimal(tmp.path());
        for (from, to, key) in [
            ("\"focal_px\":100.0", "\"focal_px\":\"abc\"", "camera.focal_px"),
            ("\"spot_m\":0.03", "\"spot_m\":[1]", "sensors.ir_barrier.spot_m"),
            ("\"direction\":\"rightward\"", "\"direction\":\"up\"", "scene.direction"),
            ("\"frames\":2", "\"frames\":-2", "frames"),
            ("\"cell_m\":0.01,", "", "truth.cell_m"),
        ] {
            write(tmp.path(), "meta.json", &meta_json(2).replace(from, to));
            let err = Recording::open(tmp.path()).unwrap_err().to_string();
            assert!(err.contains("meta.json") && err.contains(key), "{key}: {err}");
        }
        let extra = meta_json(2).replace("\"seed\":3,", "\"seed\":3,\"later_key\":{\"a\":1},");
        write(tmp.path(), "meta.json", &extra);
        assert_eq!(Recording::open(tmp.path()).unwrap().meta().seed, 3);
    }
}
