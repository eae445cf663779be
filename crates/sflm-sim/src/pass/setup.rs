//! The one set-up of a simulated pass: [`SimPass::new`] generates the scene and samples the
//! trajectory of a [`SimConfig`], and gives the controller's inputs (frames, speed, mount,
//! canopy band) and the truth of the same pass.

use std::borrow::Cow;

use sflm_control::{Mount, TrajectorySpeed, ZoneLayout};
use sflm_core::{Direction, Intrinsics};

use super::error::TruthError;
use super::frames::SimFrames;
use super::schedule::TrueMotion;
use super::truth::ZoneTruth;
use crate::config::SimConfig;
use crate::error::SimError;
use crate::recording::{TrajectorySample, trajectory_points};
use crate::render::{Renderer, image_direction};
use crate::scene::Scene;
use crate::wall::pass_truth;

/// A simulated pass, ready to drive the controller: the scene, one trajectory sample per frame
/// and what the controller is told about the camera and the canopy.
#[derive(Debug, Clone)]
pub struct SimPass {
    /// The configuration, validated.
    pub config: SimConfig,
    /// The camera's intrinsics.
    pub intrinsics: Intrinsics,
    /// The scene.
    pub scene: Scene,
    /// One sample per frame ([`crate::MotionProfile::trajectory`] at the camera's rate).
    pub trajectory: Vec<TrajectorySample>,
    /// The depth band of the canopy the controller thresholds, metres: the near row's leaves
    /// ([`Scene::canopy_band_m`]), or 0.8 ..= 1.2 × the wall distance for a scene without a
    /// leaf.
    pub canopy_m: (f64, f64),
}

impl SimPass {
    /// Validates `config`, generates its scene and samples its trajectory.
    pub fn new(config: SimConfig) -> Result<Self, SimError> {
        config.validate()?;
        let intrinsics = config.camera.intrinsics()?;
        let scene = Scene::generate(&config)?;
        let trajectory = config.motion.trajectory(
            config.length_m,
            config.camera.fps,
            config.encoder.ticks_per_m,
            config.seed,
        );
        let d = config.scene.wall_distance_m;
        let canopy_m = scene.canopy_band_m().unwrap_or((d * 0.8, d * 1.2));
        Ok(Self {
            config,
            intrinsics,
            scene,
            trajectory,
            canopy_m,
        })
    }

    /// Image motion of the static scene.
    pub fn direction(&self) -> Direction {
        image_direction(&self.intrinsics)
    }

    /// Where the camera is: its height and the distance to the wall.
    pub fn mount(&self) -> Mount {
        Mount {
            camera_height_m: self.config.camera.height_m,
            wall_distance_m: self.config.scene.wall_distance_m,
        }
    }

    /// The true trajectory as the controller's speed source.
    pub fn speed(&self) -> Result<TrajectorySpeed, sflm_control::Error> {
        TrajectorySpeed::new(trajectory_points(&self.trajectory))
    }

    /// The frames, rendered one by one as the controller asks for them.
    pub fn frames(&self) -> SimFrames<'_> {
        SimFrames::new(Cow::Borrowed(&self.scene), self.renderer(), &self.trajectory[..])
    }

    /// The frames, owning the scene and the trajectory.
    pub fn into_frames(self) -> SimFrames<'static> {
        let renderer = self.renderer();
        SimFrames::new(Cow::Owned(self.scene), renderer, self.trajectory)
    }

    /// The true motion of the pass ([`TrueMotion::new`]).
    pub fn motion(&self) -> TrueMotion {
        TrueMotion::new(&self.config.motion, self.config.length_m, self.config.seed)
    }

    /// The true leaf fraction of `layout`'s zones along the pass ([`ZoneTruth::from_wall`] of
    /// [`crate::truth_wall`]), and the fraction at canopy depth, this pass's
    /// [`SimPass::canopy_m`], whatever the surface ([`ZoneTruth::from_depth`] of
    /// [`crate::truth_walls`]' depth map, the depth oracle's input): both drawn on this pass's
    /// own scene rather than a second one generated from the configuration.
    pub fn truths(&self, layout: &ZoneLayout) -> Result<(ZoneTruth, ZoneTruth), TruthError> {
        let (leaf, depth) = pass_truth(&self.config, &self.intrinsics, &self.scene)?;
        Ok((
            ZoneTruth::from_wall(&leaf, layout)?,
            ZoneTruth::from_depth(&depth, self.canopy_m, layout)?,
        ))
    }

    fn renderer(&self) -> Renderer {
        Renderer::new(self.intrinsics, self.config.camera.height_m)
    }
}
