//! Ray casts against the world's static colliders through a bounding-volume
//! hierarchy built once, top-down with the surface-area heuristic (parry's
//! binned builder). The broad phase's own tree is built by insertion for
//! moving bodies; for the LiDAR's thousands of rays per frame against a
//! world that never moves, a tree built in one go answers faster.

use rapier3d::parry::partitioning::{Bvh, BvhBuildStrategy};
use rapier3d::prelude::*;

use crate::Surface;

/// The static colliders (all but the ground plane), ready for ray casts.
pub(crate) struct StaticScene {
    bvh: Bvh,
    parts: Vec<(Pose, SharedShape, Surface)>,
}

impl StaticScene {
    /// Gathers every collider without a parent body except `ground`.
    pub(crate) fn new(colliders: &ColliderSet, ground: ColliderHandle) -> Self {
        let mut parts = Vec::new();
        let mut aabbs = Vec::new();
        for (handle, collider) in colliders.iter() {
            if handle == ground || collider.parent().is_some() {
                continue;
            }
            let Some(surface) = Surface::from_code(collider.user_data) else {
                continue;
            };
            aabbs.push(collider.compute_aabb());
            parts.push((
                *collider.position(),
                collider.shared_shape().clone(),
                surface,
            ));
        }
        Self {
            bvh: Bvh::from_leaves(BvhBuildStrategy::Binned, &aabbs),
            parts,
        }
    }

    /// The nearest hit within `max_toi` along `ray`.
    pub(crate) fn cast_ray(&self, ray: &Ray, max_toi: Real) -> Option<(Real, Surface)> {
        let (index, toi) = self.bvh.cast_ray(ray, max_toi, |i, best| {
            let (pose, shape, _) = &self.parts[i as usize];
            shape.cast_ray(pose, ray, best, true)
        })?;
        Some((toi, self.parts[index as usize].2))
    }
}
