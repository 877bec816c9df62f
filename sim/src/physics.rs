//! rapier3d physics: the floor and the world's obstacles as fixed boxes, movers with
//! a body as kinematic boxes driven along their routes, the robot from its URDF
//! (rapier3d-urdf, impulse joints) with a force-based velocity motor on each wheel.
//!
//! Skid steering is left to the contact model: the wheels cannot steer, so every
//! turn scrubs them sideways, the robot turns slower than a differential drive
//! would and the encoders disagree with the motion. That is where the odometry's
//! drift comes from; nothing synthetic is added.

use std::collections::HashSet;
use std::path::Path;

use nalgebra::Isometry3;
use rapier3d::prelude::*;
use rapier3d_urdf::{UrdfLoaderOptions, UrdfRobot};

use crate::error::{Error, Result};
use crate::robot::Robot;
use crate::world::World;

/// Standard gravity, m/s².
const GRAVITY_MPS2: f32 = 9.81;
/// The floor slab: half its thickness (its top is z = 0) and how far it reaches
/// past the building on every side, m.
const FLOOR_HALF_THICKNESS_M: f32 = 0.25;
const FLOOR_MARGIN_M: f32 = 1.0;
/// Friction coefficients of the floor and of the obstacles' boxes. rapier averages
/// the two colliders' coefficients of a contact (its default combine rule).
const FLOOR_FRICTION: f32 = 1.0;
const OBSTACLE_FRICTION: f32 = 0.5;
/// Height of the wheels' bottoms above the floor when the robot is placed, m, so
/// that it starts out of contact and settles onto its wheels.
const SPAWN_CLEARANCE_M: f32 = 0.002;

/// Physics settings.
#[derive(Clone, Copy, Debug)]
pub struct PhysicsConfig {
    /// Step, s. Default 0.01 (100 Hz). A run takes one magnetometer reading and one
    /// ground-truth pose per step.
    pub dt: f64,
    /// The wheels' friction coefficient. Default 0.8 (rubber on sealed concrete);
    /// averaged with the floor's 1.0, the wheel–floor contact has 0.9.
    pub wheel_friction: f64,
    /// Velocity motor gain, N·m·s/rad. Default 20.
    pub motor_damping: f64,
    /// Motor torque limit per wheel, N·m. Default 15 (hub motors).
    pub motor_max_torque: f64,
}

impl Default for PhysicsConfig {
    fn default() -> Self {
        Self {
            dt: 0.01,
            wheel_friction: 0.8,
            motor_damping: 20.0,
            motor_max_torque: 15.0,
        }
    }
}

struct WheelJoint {
    handle: ImpulseJointHandle,
    left: bool,
    last_wrapped: f32,
    angle: f64,
}

/// The simulated world and robot.
pub struct Physics {
    gravity: Vector,
    params: IntegrationParameters,
    pipeline: PhysicsPipeline,
    islands: IslandManager,
    broad_phase: DefaultBroadPhase,
    narrow_phase: NarrowPhase,
    bodies: RigidBodySet,
    colliders: ColliderSet,
    impulse_joints: ImpulseJointSet,
    multibody_joints: MultibodyJointSet,
    soft_bodies: SoftBodySet,
    ccd: CCDSolver,
    chassis: RigidBodyHandle,
    robot_colliders: Vec<ColliderHandle>,
    obstacle_colliders: HashSet<ColliderHandle>,
    /// The building's fixed body and each obstacle's box with its collider, so a
    /// change of the building ([`Physics::change_obstacles`]) finds them.
    ground: RigidBodyHandle,
    obstacle_boxes: Vec<(crate::world::Obstacle, ColliderHandle)>,
    wheels: Vec<WheelJoint>,
    /// The movers that have a body ([`crate::disturbance::Mover::size_m`]).
    movers: Vec<MoverBody>,
    mover_colliders: HashSet<ColliderHandle>,
    config: PhysicsConfig,
}

/// A mover's kinematic box and the route that drives it.
struct MoverBody {
    body: RigidBodyHandle,
    mover: crate::disturbance::Mover,
    path: crate::drive::Polyline,
}

impl Physics {
    /// Build the world and place the robot's `base_link` at (x, y) with heading `yaw`,
    /// wheels just above the floor.
    pub fn new(
        world: &World,
        robot: &Robot,
        start: [f64; 3],
        config: PhysicsConfig,
    ) -> Result<Self> {
        let params = IntegrationParameters {
            dt: config.dt as f32,
            ..Default::default()
        };
        let mut bodies = RigidBodySet::new();
        let mut colliders = ColliderSet::new();

        let (ground, obstacle_boxes) = insert_building(world, &mut bodies, &mut colliders);
        let obstacle_colliders = obstacle_boxes.iter().map(|(_, h)| *h).collect();

        let [x, y, yaw] = start.map(|v| v as f32);
        let options = UrdfLoaderOptions {
            create_colliders_from_collision_shapes: true,
            create_colliders_from_visual_shapes: false,
            apply_imported_mass_props: true,
            enable_joint_collisions: false,
            make_roots_fixed: false,
            shift: Pose::from_parts(
                Vector::new(x, y, robot.wheel_radius_m as f32 + SPAWN_CLEARANCE_M),
                Rotation::from_rotation_z(yaw),
            ),
            collider_blueprint: ColliderBuilder::default()
                .density(0.0)
                .friction(config.wheel_friction as f32),
            rigid_body_blueprint: RigidBodyBuilder::dynamic().can_sleep(false),
            ..Default::default()
        };
        let physics_urdf = robot.physics_urdf();
        let urdf_robot = UrdfRobot::from_robot(&physics_urdf, options, Path::new("."));
        // Handles come back in the loader's order; names only through the URDF indices,
        // so collect them before the insert consumes the robot.
        let link_names: Vec<String> = urdf_robot
            .links
            .iter()
            .map(|l| physics_urdf.links[l.urdf_link_index].name.clone())
            .collect();
        let joint_names: Vec<String> = urdf_robot
            .joints
            .iter()
            .map(|j| physics_urdf.joints[j.urdf_joint_index].name.clone())
            .collect();
        let mut impulse_joints = ImpulseJointSet::new();
        let handles = urdf_robot.insert_using_impulse_joints(
            &mut bodies,
            &mut colliders,
            &mut impulse_joints,
        );
        let base = link_names
            .iter()
            .position(|n| n == "base_link")
            .ok_or_else(|| Error::Physics("the URDF's base_link made no rigid body".into()))?;
        let chassis = handles.links[base].body;
        let robot_colliders = handles
            .links
            .iter()
            .flat_map(|l| l.colliders.iter().map(|c| c.handle))
            .collect();
        let joint_handles: Vec<ImpulseJointHandle> =
            handles.joints.iter().map(|j| j.joint).collect();
        let wheels = wheel_motors(
            robot,
            &joint_names,
            &joint_handles,
            &mut impulse_joints,
            &config,
        )?;
        let (movers, mover_colliders) = insert_movers(world, &mut bodies, &mut colliders);
        let mut physics = Self {
            gravity: Vector::new(0.0, 0.0, -GRAVITY_MPS2),
            params,
            pipeline: PhysicsPipeline::new(),
            islands: IslandManager::new(),
            broad_phase: DefaultBroadPhase::new(),
            narrow_phase: NarrowPhase::new(),
            bodies,
            colliders,
            impulse_joints,
            multibody_joints: MultibodyJointSet::new(),
            soft_bodies: SoftBodySet::new(),
            ccd: CCDSolver::new(),
            chassis,
            robot_colliders,
            obstacle_colliders,
            ground,
            obstacle_boxes,
            wheels,
            movers,
            mover_colliders,
            config,
        };
        for w in 0..physics.wheels.len() {
            physics.wheels[w].last_wrapped = physics.wrapped_angle(w);
        }
        Ok(physics)
    }

    /// Wheel speed targets, rad/s, for the left and right sides.
    pub fn set_wheel_speeds(&mut self, left: f64, right: f64) {
        let damping = self.config.motor_damping as f32;
        for w in &self.wheels {
            let target = if w.left { left } else { right } as f32;
            if let Some(joint) = self.impulse_joints.get_mut(w.handle, true) {
                joint
                    .data
                    .set_motor_velocity(JointAxis::AngX, target, damping);
            }
        }
    }

    /// Advance one step and update the encoders.
    pub fn step(&mut self) {
        self.pipeline.step(
            self.gravity,
            &self.params,
            &mut self.islands,
            &mut self.broad_phase,
            &mut self.narrow_phase,
            &mut self.bodies,
            &mut self.colliders,
            &mut self.impulse_joints,
            &mut self.multibody_joints,
            &mut self.soft_bodies,
            &mut self.ccd,
            &(),
            &(),
        );
        for w in 0..self.wheels.len() {
            let wrapped = self.wrapped_angle(w);
            let wheel = &mut self.wheels[w];
            // Unwrap: a wheel turns far less than π per step (< 314 rad/s at 100 Hz).
            wheel.angle += f64::from(wrap_pi(wrapped - wheel.last_wrapped));
            wheel.last_wrapped = wrapped;
        }
    }

    /// The true pose of `base_link` in `map`.
    pub fn map_from_base(&self) -> Isometry3<f64> {
        let pose: nalgebra::Isometry3<f32> = (*self.bodies[self.chassis].position()).into();
        pose.cast::<f64>()
    }

    /// Linear (map frame, m/s) and angular (rad/s) velocity of `base_link`.
    pub fn base_velocity(&self) -> ([f64; 3], [f64; 3]) {
        let body = &self.bodies[self.chassis];
        let (v, w) = (body.linvel(), body.angvel());
        (
            [v.x, v.y, v.z].map(f64::from),
            [w.x, w.y, w.z].map(f64::from),
        )
    }

    /// Encoder angles of the wheels (rad, unwrapped since the start), in the URDF's
    /// wheel order.
    pub fn wheel_angles(&self) -> impl Iterator<Item = (bool, f64)> + '_ {
        self.wheels.iter().map(|w| (w.left, w.angle))
    }

    /// Wheel joint rates, rad/s, in the same order.
    pub fn wheel_rates(&self) -> Vec<f64> {
        self.wheels
            .iter()
            .map(|w| {
                let Some(joint) = self.impulse_joints.get(w.handle) else {
                    return 0.0;
                };
                let (b1, b2) = (&self.bodies[joint.body1()], &self.bodies[joint.body2()]);
                let axis = *b1.rotation() * (joint.data.local_frame1.rotation * Vector::X);
                f64::from((b2.angvel() - b1.angvel()).dot(axis))
            })
            .collect()
    }

    /// Each wheel motor's torque, N·m, in the URDF's wheel order: the force-based
    /// velocity motor's law `τ = d · (ω_target − ω)` clamped to its limit, at the
    /// joint's current rate (what the motor demands of its windings now).
    pub fn wheel_torques_nm(&self) -> Vec<f64> {
        let rates = self.wheel_rates();
        self.wheels
            .iter()
            .zip(rates)
            .map(|(w, rate)| {
                let Some(motor) = self
                    .impulse_joints
                    .get(w.handle)
                    .and_then(|j| j.data.motor(JointAxis::AngX))
                else {
                    return 0.0;
                };
                let max = f64::from(motor.max_force);
                (f64::from(motor.damping) * (f64::from(motor.target_vel) - rate)).clamp(-max, max)
            })
            .collect()
    }

    /// A change of the building ([`crate::changes`]): the boxes equal to `removed`
    /// leave the physics, `added` enter it (as obstacles, like the building's).
    pub fn change_obstacles(
        &mut self,
        removed: &[crate::world::Obstacle],
        added: &[crate::world::Obstacle],
    ) {
        let (gone, kept): (Vec<_>, Vec<_>) = std::mem::take(&mut self.obstacle_boxes)
            .into_iter()
            .partition(|(o, _)| removed.contains(o));
        self.obstacle_boxes = kept;
        for (_, handle) in gone {
            self.colliders.remove(
                handle,
                &mut self.islands,
                &mut self.bodies,
                &mut self.soft_bodies,
                true,
            );
            self.obstacle_colliders.remove(&handle);
        }
        for o in added {
            let handle = insert_box(o, self.ground, &mut self.bodies, &mut self.colliders);
            self.obstacle_colliders.insert(handle);
            self.obstacle_boxes.push((*o, handle));
        }
    }

    /// Drive the movers' bodies to where their routes have them at `t_s`, which the
    /// next [`Physics::step`] reaches.
    pub fn move_movers(&mut self, t_s: f64) {
        for m in &self.movers {
            let pose = mover_pose(m, t_s);
            if let Some(body) = self.bodies.get_mut(m.body) {
                body.set_next_kinematic_position(pose);
            }
        }
    }

    /// Whether any part of the robot penetrates an obstacle (not merely comes within
    /// the contact prediction distance).
    pub fn touching_obstacle(&self) -> bool {
        self.touching(&self.obstacle_colliders)
    }

    /// Whether any part of the robot penetrates a mover's body.
    pub fn touching_mover(&self) -> bool {
        !self.mover_colliders.is_empty() && self.touching(&self.mover_colliders)
    }

    fn touching(&self, others: &HashSet<ColliderHandle>) -> bool {
        self.robot_colliders.iter().any(|&c| {
            self.narrow_phase.contact_pairs_with(c).any(|pair| {
                let other = if pair.collider1 == c {
                    pair.collider2
                } else {
                    pair.collider1
                };
                others.contains(&other)
                    && pair
                        .manifolds()
                        .iter()
                        .any(|m| m.points.iter().any(|p| p.dist <= 0.0))
            })
        })
    }

    /// Twist of a wheel about its axis relative to the chassis, wrapped to (−π, π].
    fn wrapped_angle(&self, w: usize) -> f32 {
        let Some(joint) = self.impulse_joints.get(self.wheels[w].handle) else {
            return 0.0;
        };
        let (b1, b2) = (&self.bodies[joint.body1()], &self.bodies[joint.body2()]);
        let f1 = *b1.rotation() * joint.data.local_frame1.rotation;
        let f2 = *b2.rotation() * joint.data.local_frame2.rotation;
        let q = f1.inverse() * f2;
        wrap_pi(2.0 * q.x.atan2(q.w))
    }
}

/// The fixed part of the world: the floor slab and the obstacles' boxes, on one
/// fixed body; returns the obstacles' colliders.
fn insert_building(
    world: &World,
    bodies: &mut RigidBodySet,
    colliders: &mut ColliderSet,
) -> (
    RigidBodyHandle,
    Vec<(crate::world::Obstacle, ColliderHandle)>,
) {
    let ground = bodies.insert(RigidBodyBuilder::fixed());
    let [sx, sy] = world.size_m.map(|v| v as f32);
    // Floor slab with its top at z = 0, a little larger than the building.
    colliders.insert_with_parent(
        ColliderBuilder::cuboid(
            sx / 2.0 + FLOOR_MARGIN_M,
            sy / 2.0 + FLOOR_MARGIN_M,
            FLOOR_HALF_THICKNESS_M,
        )
        .translation(Vector::new(sx / 2.0, sy / 2.0, -FLOOR_HALF_THICKNESS_M))
        .friction(FLOOR_FRICTION),
        ground,
        bodies,
    );
    let boxes = world
        .obstacles()
        .into_iter()
        .map(|o| (o, insert_box(&o, ground, bodies, colliders)))
        .collect();
    (ground, boxes)
}

/// A kinematic box per mover with a size, standing on the floor where its route has
/// it at t = 0.
fn insert_movers(
    world: &World,
    bodies: &mut RigidBodySet,
    colliders: &mut ColliderSet,
) -> (Vec<MoverBody>, HashSet<ColliderHandle>) {
    let mut handles = HashSet::new();
    let movers = world
        .movers
        .iter()
        .filter_map(|mover| {
            let [length, width, height] = mover.size_m?.map(|v| v as f32);
            let mut placed = MoverBody {
                body: RigidBodyHandle::invalid(),
                mover: mover.clone(),
                path: mover.path(),
            };
            placed.body = bodies.insert(
                RigidBodyBuilder::kinematic_position_based().pose(mover_pose(&placed, 0.0)),
            );
            let collider = colliders.insert_with_parent(
                ColliderBuilder::cuboid(length / 2.0, width / 2.0, height / 2.0)
                    .translation(Vector::new(0.0, 0.0, height / 2.0))
                    .friction(OBSTACLE_FRICTION),
                placed.body,
                bodies,
            );
            handles.insert(collider);
            Some(placed)
        })
        .collect();
    (movers, handles)
}

/// A mover body's pose at `t_s`: on the floor, heading along its route's segment.
fn mover_pose(m: &MoverBody, t_s: f64) -> Pose {
    let ([x, y], heading) = m.mover.floor_pose_on(&m.path, t_s);
    Pose::from_parts(
        Vector::new(x as f32, y as f32, 0.0),
        Rotation::from_rotation_z(heading as f32),
    )
}

fn insert_box(
    o: &crate::world::Obstacle,
    ground: RigidBodyHandle,
    bodies: &mut RigidBodySet,
    colliders: &mut ColliderSet,
) -> ColliderHandle {
    let [cx, cy, cz] = o.center_m.map(|v| v as f32);
    let [hx, hy, hz] = o.half_extents_m.map(|v| v as f32);
    colliders.insert_with_parent(
        ColliderBuilder::cuboid(hx, hy, hz)
            .translation(Vector::new(cx, cy, cz))
            .friction(OBSTACLE_FRICTION),
        ground,
        bodies,
    )
}

/// A force-based velocity motor on each of the robot's wheel joints, found by name
/// among the loaded joints (`joint_names[i]` made `joint_handles[i]`).
fn wheel_motors(
    robot: &Robot,
    joint_names: &[String],
    joint_handles: &[ImpulseJointHandle],
    impulse_joints: &mut ImpulseJointSet,
    config: &PhysicsConfig,
) -> Result<Vec<WheelJoint>> {
    let mut wheels = Vec::new();
    for wheel in &robot.wheels {
        let index = joint_names
            .iter()
            .position(|n| *n == wheel.joint)
            .ok_or_else(|| {
                Error::Physics(format!(
                    "wheel joint '{}' made no rapier joint",
                    wheel.joint
                ))
            })?;
        let handle = joint_handles[index];
        let joint = impulse_joints
            .get_mut(handle, true)
            .ok_or_else(|| Error::Physics("lost a wheel joint".into()))?;
        // The loader aligns the joint's local x with the URDF axis, so the wheel turns about AngX.
        joint
            .data
            .set_motor_model(JointAxis::AngX, MotorModel::ForceBased)
            .set_motor_velocity(JointAxis::AngX, 0.0, config.motor_damping as f32)
            .set_motor_max_force(JointAxis::AngX, config.motor_max_torque as f32);
        wheels.push(WheelJoint {
            handle,
            left: wheel.left,
            last_wrapped: 0.0,
            angle: 0.0,
        });
    }
    Ok(wheels)
}

fn wrap_pi(a: f32) -> f32 {
    let tau = std::f32::consts::TAU;
    let mut a = a % tau;
    if a > std::f32::consts::PI {
        a -= tau;
    }
    if a <= -std::f32::consts::PI {
        a += tau;
    }
    a
}
