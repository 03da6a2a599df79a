//! Forward kinematics and Jacobians.
//!
//! [`FkState`] is caller-owned scratch holding the world pose of every moving frame for one
//! configuration. Frame 0 is the base frame, `world_from_base = Translation(x, y, 0) * Rz(yaw)`;
//! frame `k > 0` is the child frame of moving joint `k - 1`. Links sit at fixed offsets in their
//! frame, so any link pose is one multiplication away.
//!
//! Jacobians are 3 x dof matrices of the world-frame derivative of a point (position Jacobian) or
//! of the angular velocity (rotation Jacobian) with respect to `q`, base columns first.

use nalgebra::{Isometry3, Matrix3xX, Point3, Translation3, UnitQuaternion, Vector3};

use parry3d_f64::bounding_volume::Aabb;
use parry3d_f64::math::Pose;

use crate::geometry::to_pose;
use crate::model::{Motion, RobotModel};

/// World poses of the moving frames for one configuration (scratch; reuse it across calls).
#[derive(Debug, Clone)]
pub struct FkState {
    pub(crate) frames: Vec<Isometry3<f64>>,
    pub(crate) geoms: GeometryCache,
}

impl FkState {
    /// Scratch sized for `model`, at the identity.
    pub fn new(model: &RobotModel) -> FkState {
        FkState {
            frames: vec![Isometry3::identity(); model.joints.len() + 1],
            geoms: Default::default(),
        }
    }

    /// Computes every frame for configuration `q` (`q.len() == model.dof()`).
    ///
    /// Complexity: one isometry product per moving joint.
    pub fn update(&mut self, model: &RobotModel, q: &[f64]) {
        debug_assert_eq!(q.len(), model.dof());
        self.geoms.valid = false;
        self.frames[0] = Isometry3::from_parts(
            Translation3::new(q[0], q[1], 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), q[2]),
        );
        for (k, j) in model.joints.iter().enumerate() {
            let value = j.scale * q[j.var] + j.offset;
            let parent = self.frames[j.parent];
            let joint_frame = parent * j.parent_from_joint;
            self.frames[k + 1] = match j.motion {
                Motion::Revolute => {
                    let rot = UnitQuaternion::from_axis_angle(&j.axis, value);
                    Isometry3::from_parts(joint_frame.translation, joint_frame.rotation * rot)
                }
                Motion::Prismatic => {
                    let t = joint_frame.rotation * (j.axis.into_inner() * value);
                    Isometry3::from_parts(
                        Translation3::from(joint_frame.translation.vector + t),
                        joint_frame.rotation,
                    )
                }
            };
        }
    }

    /// World pose of a moving frame.
    pub fn frame(&self, frame: usize) -> &Isometry3<f64> {
        &self.frames[frame]
    }

    /// World pose of a link (by index into [`RobotModel::links`]).
    pub fn link_pose(&self, model: &RobotModel, link: usize) -> Isometry3<f64> {
        let l = &model.links[link];
        self.frames[l.frame] * l.frame_from_link
    }

    /// World pose of the end-effector link.
    pub fn ee_pose(&self, model: &RobotModel) -> Isometry3<f64> {
        self.link_pose(model, model.ee_link)
    }

    /// World position of the end-effector link origin.
    pub fn ee_position(&self, model: &RobotModel) -> Point3<f64> {
        let l = &model.links[model.ee_link];
        self.frames[l.frame] * Point3::from(l.frame_from_link.translation.vector)
    }

    /// Position Jacobian of a world point rigidly attached to `frame`, written into `out`
    /// (3 x dof, cleared first).
    pub fn point_jacobian(
        &self,
        model: &RobotModel,
        frame: usize,
        point: &Point3<f64>,
        out: &mut Matrix3xX<f64>,
    ) {
        out.fill(0.0);
        out[(0, 0)] = 1.0;
        out[(1, 1)] = 1.0;
        // d/dyaw of a point: z x (p - base origin).
        let base = self.frames[0].translation.vector;
        out[(0, 2)] = -(point.y - base.y);
        out[(1, 2)] = point.x - base.x;
        if frame == 0 {
            return;
        }
        for &k in &model.joints[frame - 1].ancestors {
            let j = &model.joints[k];
            let f = &self.frames[k + 1];
            let axis = f.rotation * j.axis.into_inner();
            let col = match j.motion {
                Motion::Revolute => axis.cross(&(point.coords - f.translation.vector)),
                Motion::Prismatic => axis,
            } * j.scale;
            for r in 0..3 {
                out[(r, j.var)] += col[r];
            }
        }
    }

    /// Rotation (angular velocity) Jacobian of `frame`, written into `out` (3 x dof).
    pub fn rotation_jacobian(&self, model: &RobotModel, frame: usize, out: &mut Matrix3xX<f64>) {
        out.fill(0.0);
        out[(2, 2)] = 1.0;
        if frame == 0 {
            return;
        }
        for &k in &model.joints[frame - 1].ancestors {
            let j = &model.joints[k];
            if j.motion == Motion::Revolute {
                let axis = self.frames[k + 1].rotation * j.axis.into_inner() * j.scale;
                for r in 0..3 {
                    out[(r, j.var)] += axis[r];
                }
            }
        }
    }

    /// Position Jacobian of the end-effector link origin (3 x dof).
    pub fn ee_jacobian(&self, model: &RobotModel, out: &mut Matrix3xX<f64>) {
        let p = self.ee_position(model);
        self.point_jacobian(model, model.links[model.ee_link].frame, &p, out);
    }

    /// Rotation Jacobian of the end-effector link (3 x dof).
    pub fn ee_rotation_jacobian(&self, model: &RobotModel, out: &mut Matrix3xX<f64>) {
        self.rotation_jacobian(model, model.links[model.ee_link].frame, out);
    }
}

impl RobotModel {
    /// End-effector position for `q` (allocates scratch; use [`FkState`] in loops).
    pub fn ee_position(&self, q: &[f64]) -> Point3<f64> {
        let mut s = FkState::new(self);
        s.update(self, q);
        s.ee_position(self)
    }

    /// Frame index a link is attached to.
    pub fn link_frame(&self, link: usize) -> usize {
        self.links[link].frame
    }
}

/// Per-configuration world poses and AABBs of the robot's geometries (part of [`FkState`]).
#[derive(Debug, Clone, Default)]
pub(crate) struct GeometryCache {
    pub(crate) poses: Vec<Pose>,
    pub(crate) aabbs: Vec<Aabb>,
    pub(crate) valid: bool,
}

impl FkState {
    /// World poses and AABBs of every collision geometry, computed once per configuration.
    pub(crate) fn geometry<'a>(&'a mut self, model: &RobotModel) -> &'a GeometryCache {
        if !self.geoms.valid {
            self.geoms.poses.clear();
            self.geoms.aabbs.clear();
            for g in &model.geometries {
                let pose = to_pose(&(self.frames[g.frame] * g.frame_from_shape));
                self.geoms.aabbs.push(g.parry.compute_aabb(&pose));
                self.geoms.poses.push(pose);
            }
            self.geoms.valid = true;
        }
        &self.geoms
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ARM: &str = r#"<robot name="arm">
      <link name="root"/><link name="l1"/><link name="l2"/><link name="l3"/><link name="side"/><link name="tool"/>
      <joint name="lift" type="prismatic"><parent link="root"/><child link="l1"/>
        <origin xyz="0.1 0 0.5" rpy="0 0 0.3"/><axis xyz="0 0 1"/><limit lower="0" upper="0.5" effort="1" velocity="1"/></joint>
      <joint name="shoulder" type="revolute"><parent link="l1"/><child link="l2"/>
        <origin xyz="0 0.2 0" rpy="0.2 0 0"/><axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
      <joint name="elbow" type="continuous"><parent link="l2"/><child link="l3"/>
        <origin xyz="0.4 0 0" rpy="0 0.1 0"/><axis xyz="1 0 1"/></joint>
      <joint name="follow" type="revolute"><parent link="l1"/><child link="side"/>
        <origin xyz="0 -0.2 0"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/>
        <mimic joint="shoulder" multiplier="0.5" offset="0.1"/></joint>
      <joint name="tool_joint" type="fixed"><parent link="l3"/><child link="tool"/><origin xyz="0.3 0 0.05"/></joint>
    </robot>"#;

    fn model() -> RobotModel {
        RobotModel::from_urdf_str(ARM, "tool").expect("loads")
    }

    /// Naive FK: chain every URDF joint transform explicitly.
    fn naive_tool(q: &[f64]) -> Point3<f64> {
        let rpy = |r: f64, p: f64, y: f64| UnitQuaternion::from_euler_angles(r, p, y);
        let base = Isometry3::from_parts(
            Translation3::new(q[0], q[1], 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), q[2]),
        );
        let lift = Isometry3::from_parts(Translation3::new(0.1, 0.0, 0.5), rpy(0.0, 0.0, 0.3))
            * Isometry3::translation(0.0, 0.0, q[3]);
        let shoulder = Isometry3::from_parts(Translation3::new(0.0, 0.2, 0.0), rpy(0.2, 0.0, 0.0))
            * Isometry3::from_parts(
                Translation3::identity(),
                UnitQuaternion::from_axis_angle(&Vector3::y_axis(), q[4]),
            );
        let axis = nalgebra::Unit::new_normalize(Vector3::new(1.0, 0.0, 1.0));
        let elbow = Isometry3::from_parts(Translation3::new(0.4, 0.0, 0.0), rpy(0.0, 0.1, 0.0))
            * Isometry3::from_parts(
                Translation3::identity(),
                UnitQuaternion::from_axis_angle(&axis, q[5]),
            );
        base * lift * shoulder * elbow * Point3::new(0.3, 0.0, 0.05)
    }

    #[test]
    fn fk_matches_naive_chain_product() {
        let m = model();
        assert_eq!(
            m.dof(),
            6,
            "base + lift + shoulder + elbow; the mimic is not a variable"
        );
        let mut s = FkState::new(&m);
        for q in [
            [0.0; 6],
            [0.3, -1.2, 2.0, 0.2, 0.7, -2.5],
            [-4.0, 2.0, -3.0, 0.45, -1.9, 3.0],
        ] {
            s.update(&m, &q);
            let a = s.ee_position(&m);
            let b = naive_tool(&q);
            assert!((a - b).norm() < 1e-12, "{a} vs {b}");
        }
    }

    fn finite_difference_check(m: &RobotModel, q: &[f64], frame: usize, local: Point3<f64>) {
        let mut s = FkState::new(m);
        s.update(m, q);
        let p = s.frames[frame] * local;
        let mut jac = Matrix3xX::zeros(m.dof());
        s.point_jacobian(m, frame, &p, &mut jac);
        let mut rjac = Matrix3xX::zeros(m.dof());
        s.rotation_jacobian(m, frame, &mut rjac);
        let h = 1e-6;
        for i in 0..m.dof() {
            let mut qp = q.to_vec();
            let mut qm = q.to_vec();
            qp[i] += h;
            qm[i] -= h;
            s.update(m, &qp);
            let pp = s.frames[frame] * local;
            let rp = s.frames[frame].rotation;
            s.update(m, &qm);
            let pm = s.frames[frame] * local;
            let rm = s.frames[frame].rotation;
            let fd = (pp - pm) / (2.0 * h);
            let col = jac.column(i);
            assert!(
                (fd - col).norm() < 1e-6,
                "position column {i}: fd {fd} analytic {col}"
            );
            let w = (rp * rm.inverse()).scaled_axis() / (2.0 * h);
            let rcol = rjac.column(i);
            assert!(
                (w - rcol).norm() < 1e-6,
                "rotation column {i}: fd {w} analytic {rcol}"
            );
        }
    }

    #[test]
    fn jacobians_match_finite_differences() {
        let m = model();
        let tool = m.link_index("tool").expect("tool");
        let side = m.link_index("side").expect("side");
        for q in [
            [0.5, -0.2, 0.4, 0.1, 0.3, -0.7],
            [1.0, 2.0, -2.5, 0.4, -1.5, 2.2],
        ] {
            let ee_local = Point3::from(m.links[tool].frame_from_link.translation.vector);
            finite_difference_check(&m, &q, m.link_frame(tool), ee_local);
            // The mimic joint's frame: its column lands on the leader's variable.
            finite_difference_check(&m, &q, m.link_frame(side), Point3::new(0.1, 0.2, -0.3));
        }
    }

    #[test]
    fn ee_jacobian_is_point_jacobian_of_the_tool() {
        let m = model();
        let q = [0.5, -0.2, 0.4, 0.1, 0.3, -0.7];
        let mut s = FkState::new(&m);
        s.update(&m, &q);
        let mut a = Matrix3xX::zeros(m.dof());
        s.ee_jacobian(&m, &mut a);
        let tool = m.link_index("tool").expect("tool");
        let mut b = Matrix3xX::zeros(m.dof());
        s.point_jacobian(&m, m.link_frame(tool), &s.ee_position(&m), &mut b);
        assert_eq!(a, b);
    }
}
