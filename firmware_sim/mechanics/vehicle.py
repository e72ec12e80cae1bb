"""The dynamic plant: a rigid body on four Mecanum wheels, driven by the motors' torques.

States: the pose (x, y, theta) in the world; the body's velocity (u, v) at the centre of the
wheels and its yaw rate w, in the body frame; each wheel's speed Omega_i [rad/s] and angle.
With the centre of mass at c = (cx, cy) from the centre of the wheels (Muir and Neuman's
rigid-body model, written at the wheels' centre):

    m (u' - w v - w^2 cx - w' cy) = Fx
    m (v' + w u - w^2 cy + w' cx) = Fy
    I_c w' + m (cx (v' + w u) - cy (u' - w v)) + m (cx^2 + cy^2) w' = Mz

where (Fx, Fy, Mz) sums the floor's forces at the four contacts (:mod:`.contact`) and the
disturbance; each wheel turns as

    (J_w + G^2 J_rotor) Omega_i' = G tau_i - G f_m(G Omega_i) - r F_w,i - r F_x,i

(tau_i the motor's torque, f_m the motor's and gearbox's friction at the motor shaft, the
wheel's rolling resistance F_w (combined with the roller's as one vector, :mod:`.contact`),
and the floor's force on the roller along x). The floor's
friction is stiff (it sticks within ``plant.slip_velocity``), and so is an ODrive's velocity
loop: each step is linearly implicit (the forces and the loops' torques linearized at the
step's start and taken at its end), which reduces to one symmetric positive definite 3 x 3
solve for the body, the wheels eliminated. The energy account takes each force's work at the
step's midpoint velocities, for which the step's kinetic energy change is exactly that work.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from mecanum_hil.firmware_sim.electrical import COULOMB_SMOOTHING
from mecanum_hil.firmware_sim.mechanics import TWO_PI, TorqueLaw, balance
from mecanum_hil.firmware_sim.mechanics.contact import Contact, contacts
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.kinematics import WHEELS, Geometry, inverse
from mecanum_hil.mecanum.noise import VelocityDisturbance


class Vehicle:
    """The robot's body, wheels and rollers; the four motors' speeds and angles."""

    def __init__(self, scenario: config.Scenario) -> None:
        robot, plant, drive = scenario.robot, scenario.plant, scenario.drive
        self.contacts = contacts(scenario)
        self.r = robot.wheel_radius
        self.gear = robot.gear_ratio
        self.directions = [robot.direction(w) for w in WHEELS]
        self.to_motor = [d * self.gear / TWO_PI for d in self.directions]
        """Motor [rev/s] per wheel [rad/s]."""
        self.mass = plant.mass
        self.cx, self.cy = plant.com_offset
        self.yaw_inertia = plant.yaw_inertia
        self.wheel_inertia = plant.wheel_inertia + self.gear**2 * drive.rotor_inertia
        """Each wheel's spin inertia, its motor's rotor reflected through the gear [kg m^2]."""
        self.motor_inertia = (
            drive.rotor_inertia
            + (plant.wheel_inertia + plant.mass * self.r**2 / 4.0) / self.gear**2
        )
        self.slip_velocity = plant.slip_velocity
        self.roller_radius = plant.roller_radius
        self.on_blocks = plant.on_blocks
        self.viscous = drive.viscous_friction
        self.coulomb = drive.coulomb_friction
        self.kt = drive.torque_constant
        self.resistance = drive.phase_resistance
        self._set_step_constants(drive)
        self._start_at(scenario.initial_state, robot.geometry)
        self.force = (0.0, 0.0, 0.0)
        """The disturbance on the body: (Fx [N], Fy [N]) at the centre of mass, Mz [Nm]."""
        self.push: tuple[float, float] | None = None
        """A force on the body at its centre of mass, world frame (Fx [N], Fy [N]), counted
        with the disturbance (``faults.push``); None: none."""
        self.slip = [0.0] * 4
        self.rolling_speed = [0.0] * 4
        self.power = [0.0] * 4
        self._terms: list[tuple[float, ...]] = [()] * 4
        """Per wheel, the last step's linearization (:meth:`_wheel_terms`)."""
        self.contact_force = [(0.0, 0.0)] * 4
        """Each contact's floor force at the end of the last step, (F_a, F_b) along the roller's
        axis and its rolling direction [N]: with the normal load, what its bearing carries."""
        self._energy = dict.fromkeys(
            ("electrical", "copper", "motor_friction", "rolling", "roller", "slip", "disturbance"),
            0.0,
        )
        self._initial_kinetic = self.kinetic_energy()
        """What the scenario's initial velocity gave the robot [J]: the account counts from it."""

    def _set_step_constants(self, drive: config.Drive) -> None:
        """What a step reads of the robot, worked out once: the body's mass matrix, each wheel's
        constants (its grip as :meth:`set_grip` changes it), the motor's friction at the wheel
        and its copper loss."""
        m, cx, cy = self.mass, self.cx, self.cy
        self._mass_matrix = (
            m, 0.0, -m * cy,
            m, m * cx,
            self.yaw_inertia + m * (cx * cx + cy * cy),
        )  # fmt: skip
        """The body's mass matrix at the wheels' centre, upper triangle by rows."""
        gear = self.gear
        self._wheels = [
            _step_constants(c, self.r, gear * d, gear)
            for c, d in zip(self.contacts, self.directions, strict=True)
        ]
        """Per wheel, what a step needs: the contact's alpha and beta, r a_x and r b_x, its grip,
        normal load and rolling resistances [N], its bearing's coefficient, the gear signed by
        the motor's direction, the gear, the wheel radius."""
        self._viscous2 = gear * gear * drive.viscous_friction
        """The motor's viscous friction at the wheel [Nm s/rad]."""
        self._coulomb1 = gear * drive.coulomb_friction
        """Its Coulomb friction at the wheel [Nm]."""
        self._copper_per_nm2 = 1.5 * drive.phase_resistance / drive.torque_constant**2
        """Copper loss per squared motor torque [W/Nm^2]."""

    def _start_at(self, start: config.InitialState, geometry: Geometry) -> None:
        """The scenario's initial pose and velocity, and the motors' speeds and angles at it."""
        self.x, self.y, self.theta = start.x, start.y, start.theta
        self.u, self.v, self.w = start.v1, start.v2, 0.0
        """The scenario's initial velocity is the body's, the wheels rolling with it."""
        self.omega = list(inverse(geometry, start.v1, start.v2, 0.0))
        """Wheel speeds [rad/s]."""
        if self.on_blocks:
            self.u = self.v = 0.0
            self.omega = [0.0] * 4
        self.motor_speed = [k * om for k, om in zip(self.to_motor, self.omega, strict=True)]
        self.motor_angle = [0.0] * 4
        self.motor_torque = [0.0] * 4
        self.mean_speed = [0.0] * 4

    @property
    def pose(self) -> tuple[float, float, float]:
        return self.x, self.y, self.theta

    def grips(self) -> list[float]:
        """Each wheel's grip, mu N [N], in wheel order."""
        return [wheel[8] for wheel in self._wheels]

    def set_grip(self, i: int, grip: float) -> None:
        """Wheel i's grip from the next step on [N] (the floor under it changed)."""
        wheel = self._wheels[i]
        self._wheels[i] = (*wheel[:8], grip, *wheel[9:])

    @property
    def twist(self) -> tuple[float, float, float]:
        """The body's velocity (u [m/s], v [m/s], w [rad/s]) at the wheels' centre."""
        return self.u, self.v, self.w

    def disturb(self, noise: VelocityDisturbance, t: float) -> None:
        """The paper's noise acts where the paper puts it, on the accelerations: n1 and n2
        [m/s^2] as a force m n on the body (body frame, at the centre of mass), n3 as a yaw
        torque I_c n3 (a body's yaw rate changes only through a torque)."""
        noise.advance(t)
        n1, n2, n3 = noise.value
        if self.on_blocks:
            return  # the blocks hold the body
        self.force = (self.mass * n1, self.mass * n2, self.yaw_inertia * n3)

    def step(self, laws: Sequence[TorqueLaw], h: float) -> None:
        """Advance by h [s] under the four axes' laws (the module's linearly implicit step):
        each wheel linearized at the step's start and eliminated, the body's velocity change
        solved for, then the wheels, the energy account and the pose taken to the step's end."""
        fx, fy, mz = self._applied_force()
        body = _BodyStep(*self._mass_matrix, *self._generalized_force(fx, fy, mz))
        for i, wheel in enumerate(self._wheels):
            terms = self._wheel_terms(i, wheel, laws[i], h)
            body.eliminate(wheel, terms, h)
            self._terms[i] = terms
        if self.on_blocks:
            du = dv = dw = 0.0
        else:
            du, dv, dw = body.velocity_change(h)
        self._advance_wheels(du, dv, dw, h)
        self._advance_body(fx, fy, mz, du, dv, dw, h)

    def _applied_force(self) -> tuple[float, float, float]:
        """The disturbance and the push on the body, in the body frame at the step's start:
        (Fx [N], Fy [N]) at the centre of mass, Mz [Nm]."""
        fx, fy, mz = self.force
        push = self.push
        if push is not None:
            c, sn = math.cos(self.theta), math.sin(self.theta)
            fx += c * push[0] + sn * push[1]
            fy += c * push[1] - sn * push[0]
        return fx, fy, mz

    def _generalized_force(self, fx: float, fy: float, mz: float) -> tuple[float, float, float]:
        """The body's generalized force at the wheels' centre before the contacts' share: the
        applied force (Fx [N], Fy [N], Mz [Nm]) and the gyroscopic terms (explicit: neither is
        stiff) [N, N, Nm]."""
        m, cx, cy = self.mass, self.cx, self.cy
        u, v, w = self.u, self.v, self.w
        qx = fx + m * w * v + m * w * w * cx
        qy = fy - m * w * u + m * w * w * cy
        qz = cx * fy - cy * fx + mz - m * w * (cx * u + cy * v)
        return qx, qy, qz

    def _wheel_terms(
        self, i: int, wheel: tuple[float, ...], law: TorqueLaw, h: float
    ) -> tuple[float, ...]:
        """Wheel i over a step of h [s], linearized at its start: the contact's slip and forces,
        the motor's torque and friction, the wheel's rolling resistance, and what eliminating
        the wheel leaves, its speed change h (g + e . dV) / d. In one tuple: g, d, e0, e1, e2,
        s, rho, fa, ka, fb, kb, big_a, big_b, t_friction, k_friction, t_rolling, k_rolling."""
        a0, a1, a2, b0, b1, b2, rax, rbx = wheel[:8]
        gear_dir, gear, r = wheel[13:]
        u, v, w = self.u, self.v, self.w
        om = self.omega[i]
        # The contact's slip: along the roller's axis (s) and around it (rho) [m/s].
        s = a0 * u + a1 * v + a2 * w - rax * om
        rho = b0 * u + b1 * v + b2 * w - rbx * om
        q1 = r * om
        fa, ka, fb, kb, k1 = self._contact_forces(i, wheel, s, rho, q1)
        big_a, big_b = _drive_torque(law, self.to_motor[i], gear_dir, om)
        # Motor and gearbox friction at the wheel; the wheel's rolling resistance as its torque
        # r F_1.
        t_friction, k_friction = _motor_friction(om, gear, self._viscous2, self._coulomb1)
        t_rolling, k_rolling = k1 * r * q1, k1 * r * r
        inertia = self.wheel_inertia
        g = big_a + big_b * om - t_friction - t_rolling - fa * rax - fb * rbx
        d = inertia - h * (big_b - k_friction - k_rolling + ka * rax * rax + kb * rbx * rbx)
        # dg/dV = dQ/dOmega: how the wheel and the body pull on each other
        e0 = -(ka * rax * a0 + kb * rbx * b0)
        e1 = -(ka * rax * a1 + kb * rbx * b1)
        e2 = -(ka * rax * a2 + kb * rbx * b2)
        return (
            g, d, e0, e1, e2, s, rho, fa, ka, fb, kb, big_a, big_b, t_friction, k_friction,
            t_rolling, k_rolling,
        )  # fmt: skip

    def _contact_forces(
        self, i: int, wheel: tuple[float, ...], s: float, rho: float, q1: float
    ) -> tuple[float, float, float, float, float]:
        """The floor's force on wheel i's roller at slip s and rho [m/s], the wheel rolling at
        q1 = r Omega [m/s]: along the roller's axis F_a [N] and its slope k_a [N s/m], along its
        rolling direction F_b [N] and k_b [N s/m], and the wheel's rolling resistance's k_1
        [N s/m] (its force -k_1 q1).

        Regularized Coulomb forces, -bound tanh(speed / smoothing), taken at the step's end
        through their secant slope force / speed: the floor's grip along the roller's axis, the
        roller's bearing, the rolling resistances (and the motor's friction,
        :func:`_motor_friction`). Not the tangent: where friction saturates the tangent is flat,
        the force acts at full strength for the whole step, and a step that brings the speed
        through zero overshoots to where the force flips: the step chatters. Through its secant
        the force is a damper for the step, which brings the speed toward zero and never past
        it, and never more than the bound."""
        grip, load, c_w, c_r, bearing = wheel[8:13]
        vs = self.slip_velocity
        k1, k2 = _rolling_resistance(q1, rho, c_w, c_r, vs)
        # The roller's bearing, loaded by the contact's force of the last step.
        fa_last, fb_last = self.contact_force[i]
        bound = bearing * math.sqrt(load * load + fa_last * fa_last + fb_last * fb_last)
        fb, kb = _roller_force(rho, bound, k2, vs)
        fb, kb, axis_grip = _friction_circle(fb, kb, grip)
        fa, ka = _axis_force(s, axis_grip, vs)
        return fa, ka, fb, kb, k1

    def _advance_wheels(self, du: float, dv: float, dw: float, h: float) -> None:
        """The wheels at the end of a step of h [s] in which the body's velocity changed by
        (du [m/s], dv [m/s], dw [rad/s]), and the step's work of their forces in the account."""
        slip = roller = friction = rolling_loss = electrical = copper_loss = 0.0
        for i, wheel in enumerate(self._wheels):
            p_slip, p_roller, p_friction, p_rolling, power, copper = self._advance_wheel(
                i, wheel, du, dv, dw, h
            )
            slip -= p_slip
            roller -= p_roller
            friction += p_friction
            rolling_loss += p_rolling
            electrical += power
            copper_loss += copper
        energy = self._energy
        energy["slip"] += slip * h
        energy["roller"] += roller * h
        energy["motor_friction"] += friction * h
        energy["rolling"] += rolling_loss * h
        energy["electrical"] += electrical * h
        energy["copper"] += copper_loss * h

    def _advance_wheel(
        self, i: int, wheel: tuple[float, ...], du: float, dv: float, dw: float, h: float
    ) -> tuple[float, float, float, float, float, float]:
        """Wheel i at the step's end: its and its motor's speed and angle, its contact's force,
        slip and roller spin, its motor's torque and electrical power. Returns each force's
        power over the step as applied (linearized at the step's end) at the midpoint
        velocities, for which the step's kinetic energy change is exactly their work [W]: F_a
        times the slip and F_b times the roller's rolling speed (what slip and the roller take,
        negated), the motor's friction, the rolling resistance, the electrical power and its
        copper loss."""
        a0, a1, a2, b0, b1, b2, rax, rbx = wheel[:8]
        gear_dir = wheel[13]
        (g, d, e0, e1, e2, s, rho, fa, ka, fb, kb, big_a, big_b, t_friction, k_friction,
         t_rolling, k_rolling) = self._terms[i]  # fmt: skip
        om = self.omega[i]
        dom = h * (g + e0 * du + e1 * dv + e2 * dw) / d
        om1 = om + dom
        mid = om + 0.5 * dom
        ds = a0 * du + a1 * dv + a2 * dw - rax * dom
        drho = b0 * du + b1 * dv + b2 * dw - rbx * dom
        fa1, fb1 = fa + ka * ds, fb + kb * drho
        self.contact_force[i] = (fa1, fb1)
        tau = (big_a + big_b * om1) / gear_dir
        copper = self._copper_per_nm2 * tau * tau
        power = tau * gear_dir * mid + copper
        self.power[i] = power
        self.omega[i] = om1
        k = self.to_motor[i]
        self.motor_speed[i] = k * om1
        self.mean_speed[i] = k * mid
        self.motor_angle[i] += k * mid * h
        self.motor_torque[i] = tau
        self.slip[i] = s + ds
        self.rolling_speed[i] = (rho + drho) / self.roller_radius
        return (
            fa1 * (s + 0.5 * ds),
            fb1 * (rho + 0.5 * drho),
            (t_friction + k_friction * dom) * mid,
            (t_rolling + k_rolling * dom) * mid,
            power,
            copper,
        )

    def _advance_body(
        self, fx: float, fy: float, mz: float, du: float, dv: float, dw: float, h: float
    ) -> None:
        """The body's velocity and pose at the end of a step of h [s] in which its velocity
        changed by (du [m/s], dv [m/s], dw [rad/s]), and the work of the applied force
        (Fx [N], Fy [N], Mz [Nm]) in the account."""
        u, v, w = self.u, self.v, self.w
        u1, v1, w1 = u + du, v + dv, w + dw
        if not self.on_blocks:
            um, vm, wm = u + 0.5 * du, v + 0.5 * dv, w + 0.5 * dw
            cx, cy = self.cx, self.cy
            # The disturbance's force acts at the centre of mass.
            work = (fx * (um - wm * cy) + fy * (vm + wm * cx) + mz * wm) * h
            self._energy["disturbance"] += work
        self.u, self.v, self.w = u1, v1, w1
        half_h = 0.5 * h
        heading = self.theta + 0.5 * half_h * (w + w1)
        cos, sin = math.cos(heading), math.sin(heading)
        um, vm = half_h * (u + u1), half_h * (v + v1)
        self.x += um * cos - vm * sin
        self.y += um * sin + vm * cos
        self.theta += half_h * (w + w1)

    def kinetic_energy(self) -> float:
        """The body's and the spinning wheels' kinetic energy [J]."""
        u, v, w = self.u, self.v, self.w
        m00, m01, m02, m11, m12, m22 = self._mass_matrix
        body = 0.5 * (
            m00 * u * u
            + m11 * v * v
            + m22 * w * w
            + 2.0 * (m01 * u * v + m02 * u * w + m12 * v * w)
        )
        return body + 0.5 * self.wheel_inertia * sum(om * om for om in self.omega)

    def telemetry(self) -> tuple[float, ...]:
        return (*self.slip, *self.rolling_speed, *self.power)

    def account(self) -> dict[str, float]:
        return balance({**self._energy, "kinetic": self.kinetic_energy() - self._initial_kinetic})


def _step_constants(
    c: Contact, r: float, gear_dir: float, gear: float
) -> tuple[float, ...]:  # fmt: skip
    """The constants :meth:`Vehicle.step` reads of one wheel, in one tuple (Vehicle._wheels)."""
    r_ax, r_bx = r * c.ax, r * c.bx
    return (
        *c.alpha, *c.beta, r_ax, r_bx, c.grip, c.load, c.rolling, c.roller_rolling, c.bearing,
        gear_dir, gear, r,
    )  # fmt: skip


def _solve_sym3(
    a00: float, a01: float, a02: float, a11: float, a12: float, a22: float,
    b0: float, b1: float, b2: float,
) -> tuple[float, float, float]:  # fmt: skip
    """x with A x = b for a symmetric 3 x 3 A (upper triangle by rows), by Cramer's rule."""
    c00 = a11 * a22 - a12 * a12
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    det = a00 * c00 + a01 * c01 + a02 * c02
    c11 = a00 * a22 - a02 * a02
    c12 = a01 * a02 - a00 * a12
    c22 = a00 * a11 - a01 * a01
    return (
        (c00 * b0 + c01 * b1 + c02 * b2) / det,
        (c01 * b0 + c11 * b1 + c12 * b2) / det,
        (c02 * b0 + c12 * b1 + c22 * b2) / det,
    )


@dataclass(slots=True)
class _BodyStep:
    """The body's step with the wheels eliminated as they are added, (M - h dQ/dV - h^2 sum
    e e^T / d) dV = h Q + R: M the mass matrix (upper triangle by rows), Q the generalized
    force at the wheels' centre [N, N, Nm], R = h^2 sum e g / d the eliminated wheels' share."""

    m00: float
    m01: float
    m02: float
    m11: float
    m12: float
    m22: float
    qx: float
    qy: float
    qz: float
    rx: float = 0.0
    ry: float = 0.0
    rz: float = 0.0

    def eliminate(self, wheel: tuple[float, ...], terms: tuple[float, ...], h: float) -> None:
        """Add one contact's force and its Jacobian, and eliminate its wheel (its constants and
        its linearization, :meth:`Vehicle._wheel_terms`; h [s])."""
        a0, a1, a2, b0, b1, b2 = wheel[:6]
        g, d, e0, e1, e2, _, _, fa, ka, fb, kb = terms[:11]
        self.qx += fa * a0 + fb * b0
        self.qy += fa * a1 + fb * b1
        self.qz += fa * a2 + fb * b2
        hk, hb, hd = h * ka, h * kb, h * h / d
        self.m00 -= hk * a0 * a0 + hb * b0 * b0 + hd * e0 * e0
        self.m01 -= hk * a0 * a1 + hb * b0 * b1 + hd * e0 * e1
        self.m02 -= hk * a0 * a2 + hb * b0 * b2 + hd * e0 * e2
        self.m11 -= hk * a1 * a1 + hb * b1 * b1 + hd * e1 * e1
        self.m12 -= hk * a1 * a2 + hb * b1 * b2 + hd * e1 * e2
        self.m22 -= hk * a2 * a2 + hb * b2 * b2 + hd * e2 * e2
        self.rx += hd * e0 * g
        self.ry += hd * e1 * g
        self.rz += hd * e2 * g

    def velocity_change(self, h: float) -> tuple[float, float, float]:
        """The body's velocity change over the step of h [s] (du [m/s], dv [m/s], dw [rad/s])."""
        return _solve_sym3(
            self.m00, self.m01, self.m02, self.m11, self.m12, self.m22,
            h * self.qx + self.rx, h * self.qy + self.ry, h * self.qz + self.rz,
        )  # fmt: skip


def _rolling_resistance(
    q1: float, rho: float, c_w: float, c_r: float, vs: float
) -> tuple[float, float]:
    """The rolling resistances' secant slopes (k_1, k_2) [N s/m]: the wheel's over the roller's
    length (q1 = r Omega [m/s]) and the roller's around it (rho [m/s]) as one vector,
    F_j = -k_j q_j, the power N |(c_w q1, c_r rho)| tanh(|(q1, rho)| / vs) (c_w, c_r [N])."""
    speed = math.hypot(q1, rho)
    magnitude = math.hypot(c_w * q1, c_r * rho)
    if magnitude < 1e-300:
        return c_w / vs, c_r / vs
    phi = math.tanh(speed / vs) / magnitude
    return c_w * c_w * phi, c_r * c_r * phi


def _roller_force(rho: float, bound: float, k2: float, vs: float) -> tuple[float, float]:
    """The roller's resistance along its rolling direction at rho [m/s]: its bearing's friction
    up to ``bound`` [N] and its rolling resistance k2 [N s/m], F_b [N] and its slope [N s/m]."""
    x = rho / vs
    if -1e-6 < x < 1e-6:
        return -bound * x - k2 * rho, -bound / vs - k2
    fb = -bound * math.tanh(x) - k2 * rho
    return fb, fb / rho


def _friction_circle(fb: float, kb: float, grip: float) -> tuple[float, float, float]:
    """The friction circle: what the roller's resistance F_b [N] (slope kb) takes of the grip
    mu N [N] along its rolling direction is not there along its axis (nor more than mu N along
    it). Returns F_b and its slope, bounded, and the grip left along the axis [N]."""
    if fb * fb >= grip * grip:
        scale = grip / abs(fb) if fb != 0.0 else 0.0
        return fb * scale, kb * scale, 0.0
    return fb, kb, math.sqrt(grip * grip - fb * fb)


def _axis_force(s: float, axis_grip: float, vs: float) -> tuple[float, float]:
    """The floor's grip along the roller's axis at slip s [m/s], up to ``axis_grip`` [N]: F_a
    [N] and its slope [N s/m]."""
    x = s / vs
    if -1e-6 < x < 1e-6:
        return -axis_grip * x, -axis_grip / vs
    fa = -axis_grip * math.tanh(x)
    return fa, fa / s


def _drive_torque(
    law: TorqueLaw, to_motor: float, gear_dir: float, om: float
) -> tuple[float, float]:
    """The motor's torque at the wheel under ``law``, affine in the wheel's speed Omega (A [Nm]
    + B [Nm s/rad] Omega) or saturated (B = 0); om [rad/s] the speed at the step's start,
    to_motor [rev/s per rad/s], gear_dir the gear signed by the motor's direction."""
    if not law.powered:
        return 0.0, 0.0
    slope = law.gain * to_motor
    tau = law.offset + slope * om
    limit = law.limit
    if tau > limit:
        return gear_dir * limit, 0.0
    if tau < -limit:
        return -gear_dir * limit, 0.0
    return gear_dir * law.offset, gear_dir * slope


def _motor_friction(
    om: float, gear: float, viscous2: float, coulomb1: float
) -> tuple[float, float]:
    """The motor's and gearbox's friction at the wheel turning at om [rad/s] (viscous2 [Nm
    s/rad], coulomb1 [Nm] at the wheel): its torque [Nm] and secant slope [Nm s/rad]."""
    speed = gear * om
    x = speed / COULOMB_SMOOTHING
    if -1e-6 < x < 1e-6:
        k_friction = viscous2 + coulomb1 * gear / COULOMB_SMOOTHING
        return k_friction * om, k_friction
    f = coulomb1 * math.tanh(x)
    return viscous2 * om + f, viscous2 + f / om
