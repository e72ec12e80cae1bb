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

from mecanum_hil.firmware_sim.electrical import COULOMB_SMOOTHING
from mecanum_hil.firmware_sim.mechanics import TWO_PI, TorqueLaw, balance
from mecanum_hil.firmware_sim.mechanics.contact import Contact, contacts
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.kinematics import WHEELS, inverse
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
        m, cx, cy = self.mass, self.cx, self.cy
        self._mass_matrix = (
            m, 0.0, -m * cy,
            m, m * cx,
            self.yaw_inertia + m * (cx * cx + cy * cy),
        )  # fmt: skip
        """The body's mass matrix at the wheels' centre, upper triangle by rows."""
        start = scenario.initial_state
        self.x, self.y, self.theta = start.x, start.y, start.theta
        self.u, self.v, self.w = start.v1, start.v2, 0.0
        """The scenario's initial velocity is the body's, the wheels rolling with it."""
        self.omega = list(inverse(robot.geometry, start.v1, start.v2, 0.0))
        """Wheel speeds [rad/s]."""
        if self.on_blocks:
            self.u = self.v = 0.0
            self.omega = [0.0] * 4
        self.motor_speed = [k * om for k, om in zip(self.to_motor, self.omega, strict=True)]
        self.motor_angle = [0.0] * 4
        self.motor_torque = [0.0] * 4
        self.mean_speed = [0.0] * 4
        self.force = (0.0, 0.0, 0.0)
        """The disturbance on the body: (Fx [N], Fy [N]) at the centre of mass, Mz [Nm]."""
        self.push: tuple[float, float] | None = None
        """A force on the body at its centre of mass, world frame (Fx [N], Fy [N]), counted
        with the disturbance (``faults.push``); None: none."""
        self.slip = [0.0] * 4
        self.rolling_speed = [0.0] * 4
        self.power = [0.0] * 4
        gear = self.gear
        self._wheels = [
            _step_constants(c, self.r, gear * d, gear)
            for c, d in zip(self.contacts, self.directions, strict=True)
        ]
        """Per wheel, what a step needs: the contact's alpha and beta, r a_x and r b_x, its grip,
        normal load and rolling resistances [N], its bearing's coefficient, the gear signed by
        the motor's direction, the gear, the wheel radius."""
        self._terms: list[tuple[float, ...]] = [()] * 4
        self.contact_force = [(0.0, 0.0)] * 4
        """Each contact's floor force at the end of the last step, (F_a, F_b) along the roller's
        axis and its rolling direction [N]: with the normal load, what its bearing carries."""
        self._viscous2 = gear * gear * drive.viscous_friction
        """The motor's viscous friction at the wheel [Nm s/rad]."""
        self._coulomb1 = gear * drive.coulomb_friction
        """Its Coulomb friction at the wheel [Nm]."""
        self._copper_per_nm2 = 1.5 * drive.phase_resistance / drive.torque_constant**2
        """Copper loss per squared motor torque [W/Nm^2]."""
        self._energy = dict.fromkeys(
            ("electrical", "copper", "motor_friction", "rolling", "roller", "slip", "disturbance"),
            0.0,
        )
        self._initial_kinetic = self.kinetic_energy()
        """What the scenario's initial velocity gave the robot [J]: the account counts from it."""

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
        tanh = math.tanh
        vs, m, cx, cy = self.slip_velocity, self.mass, self.cx, self.cy
        u, v, w = self.u, self.v, self.w
        omega = self.omega
        viscous2, coulomb1, inertia = self._viscous2, self._coulomb1, self.wheel_inertia
        smoothing = COULOMB_SMOOTHING
        # The body's generalized force and its Jacobian: the disturbance and the gyroscopic
        # terms (explicit: neither is stiff), then each contact's share.
        fx, fy, mz = self.force
        push = self.push
        if push is not None:  # into the body frame, at the step's start
            c, sn = math.cos(self.theta), math.sin(self.theta)
            fx += c * push[0] + sn * push[1]
            fy += c * push[1] - sn * push[0]
        qx = fx + m * w * v + m * w * w * cx
        qy = fy - m * w * u + m * w * w * cy
        qz = cx * fy - cy * fx + mz - m * w * (cx * u + cy * v)
        m00, m01, m02, m11, m12, m22 = self._mass_matrix
        rx = ry = rz = 0.0  # the h^2 sum c g / d of the eliminated wheels
        terms, last = self._terms, self.contact_force
        for i, wheel in enumerate(self._wheels):
            (a0, a1, a2, b0, b1, b2, rax, rbx, grip, load, c_w, c_r, bearing, gear_dir, gear,
             r) = wheel  # fmt: skip
            om = omega[i]
            s = a0 * u + a1 * v + a2 * w - rax * om
            rho = b0 * u + b1 * v + b2 * w - rbx * om
            # Regularized Coulomb forces, -bound tanh(speed / smoothing), taken at the step's end
            # through their secant slope force / speed: the floor's grip along the roller's
            # axis, the roller's bearing, the rolling resistances (and below, the motor's
            # friction). Not the tangent: where friction saturates the tangent is flat, the
            # force acts at full strength for the whole step, and a step that brings the speed
            # through zero overshoots to where the force flips: the step chatters. Through its
            # secant the force is a damper for the step, which brings the speed toward zero and
            # never past it, and never more than the bound.
            #
            # The rolling resistances, the wheel's (over the roller's length, q1 = r Omega)
            # and the roller's (around it, rho) as one vector: F_j = -k_j q_j, the power
            # N |(c_w q1, c_r rho)| tanh(|(q1, rho)| / vs).
            q1 = r * om
            speed = math.hypot(q1, rho)
            magnitude = math.hypot(c_w * q1, c_r * rho)
            if magnitude < 1e-300:
                k1, k2 = c_w / vs, c_r / vs
            else:
                phi = tanh(speed / vs) / magnitude
                k1, k2 = c_w * c_w * phi, c_r * c_r * phi
            # The roller's bearing, loaded by the contact's force of the last step.
            fa_last, fb_last = last[i]
            bound = bearing * math.sqrt(load * load + fa_last * fa_last + fb_last * fb_last)
            x = rho / vs
            if -1e-6 < x < 1e-6:
                fb, kb = -bound * x - k2 * rho, -bound / vs - k2
            else:
                fb = -bound * tanh(x) - k2 * rho
                kb = fb / rho
            # The friction circle: what the roller's resistance takes of mu N along its rolling
            # direction is not there along its axis (nor more than mu N along it).
            if fb * fb >= grip * grip:
                scale = grip / abs(fb) if fb != 0.0 else 0.0
                fb, kb, axis_grip = fb * scale, kb * scale, 0.0
            else:
                axis_grip = math.sqrt(grip * grip - fb * fb)
            x = s / vs
            if -1e-6 < x < 1e-6:
                fa, ka = -axis_grip * x, -axis_grip / vs
            else:
                fa = -axis_grip * tanh(x)
                ka = fa / s
            # The motor's torque at the wheel, affine in Omega (A + B Omega) or saturated.
            law = laws[i]
            if law.powered:
                slope = law.gain * self.to_motor[i]
                tau = law.offset + slope * om
                limit = law.limit
                if tau > limit:
                    big_a, big_b = gear_dir * limit, 0.0
                elif tau < -limit:
                    big_a, big_b = -gear_dir * limit, 0.0
                else:
                    big_a, big_b = gear_dir * law.offset, gear_dir * slope
            else:
                big_a = big_b = 0.0
            # Motor and gearbox friction at the wheel; the wheel's rolling resistance (above)
            # as its torque r F_1.
            speed = gear * om
            x = speed / smoothing
            if -1e-6 < x < 1e-6:
                k_friction = viscous2 + coulomb1 * gear / smoothing
                t_friction = k_friction * om
            else:
                f = coulomb1 * tanh(x)
                t_friction = viscous2 * om + f
                k_friction = viscous2 + f / om
            t_rolling, k_rolling = k1 * r * q1, k1 * r * r
            g = big_a + big_b * om - t_friction - t_rolling - fa * rax - fb * rbx
            d = inertia - h * (big_b - k_friction - k_rolling + ka * rax * rax + kb * rbx * rbx)
            # dg/dV = dQ/dOmega: how the wheel and the body pull on each other
            e0 = -(ka * rax * a0 + kb * rbx * b0)
            e1 = -(ka * rax * a1 + kb * rbx * b1)
            e2 = -(ka * rax * a2 + kb * rbx * b2)
            qx += fa * a0 + fb * b0
            qy += fa * a1 + fb * b1
            qz += fa * a2 + fb * b2
            hk, hb, hd = h * ka, h * kb, h * h / d
            m00 -= hk * a0 * a0 + hb * b0 * b0 + hd * e0 * e0
            m01 -= hk * a0 * a1 + hb * b0 * b1 + hd * e0 * e1
            m02 -= hk * a0 * a2 + hb * b0 * b2 + hd * e0 * e2
            m11 -= hk * a1 * a1 + hb * b1 * b1 + hd * e1 * e1
            m12 -= hk * a1 * a2 + hb * b1 * b2 + hd * e1 * e2
            m22 -= hk * a2 * a2 + hb * b2 * b2 + hd * e2 * e2
            rx += hd * e0 * g
            ry += hd * e1 * g
            rz += hd * e2 * g
            terms[i] = (
                g, d, e0, e1, e2, s, rho, fa, ka, fb, kb, big_a, big_b, t_friction, k_friction,
                t_rolling, k_rolling,
            )  # fmt: skip
        if self.on_blocks:
            du = dv = dw = 0.0
        else:
            du, dv, dw = _solve_sym3(
                m00, m01, m02, m11, m12, m22, h * qx + rx, h * qy + ry, h * qz + rz
            )
        slip = roller = friction = rolling_loss = electrical = copper_loss = 0.0
        copper_per_nm2 = self._copper_per_nm2
        speeds, means, angles, torques = (
            self.motor_speed, self.mean_speed, self.motor_angle, self.motor_torque,
        )  # fmt: skip
        powers, slips, spins = self.power, self.slip, self.rolling_speed
        for i, wheel in enumerate(self._wheels):
            a0, a1, a2, b0, b1, b2, rax, rbx = wheel[:8]
            gear_dir = wheel[13]
            (g, d, e0, e1, e2, s, rho, fa, ka, fb, kb, big_a, big_b, t_friction, k_friction,
             t_rolling, k_rolling) = terms[i]  # fmt: skip
            om = omega[i]
            dom = h * (g + e0 * du + e1 * dv + e2 * dw) / d
            om1 = om + dom
            mid = om + 0.5 * dom
            ds = a0 * du + a1 * dv + a2 * dw - rax * dom
            drho = b0 * du + b1 * dv + b2 * dw - rbx * dom
            # Work over the step of each force as applied (linearized at the step's end), at
            # the midpoint velocities: the step's kinetic energy change is exactly their sum.
            fa1, fb1 = fa + ka * ds, fb + kb * drho
            last[i] = (fa1, fb1)
            slip -= fa1 * (s + 0.5 * ds)
            roller -= fb1 * (rho + 0.5 * drho)
            friction += (t_friction + k_friction * dom) * mid
            rolling_loss += (t_rolling + k_rolling * dom) * mid
            tau = (big_a + big_b * om1) / gear_dir
            copper = copper_per_nm2 * tau * tau
            power = tau * gear_dir * mid + copper
            electrical += power
            copper_loss += copper
            powers[i] = power
            omega[i] = om1
            k = self.to_motor[i]
            speeds[i] = k * om1
            means[i] = k * mid
            angles[i] += k * mid * h
            torques[i] = tau
            slips[i] = s + ds
            spins[i] = (rho + drho) / self.roller_radius
        energy = self._energy
        energy["slip"] += slip * h
        energy["roller"] += roller * h
        energy["motor_friction"] += friction * h
        energy["rolling"] += rolling_loss * h
        energy["electrical"] += electrical * h
        energy["copper"] += copper_loss * h
        u1, v1, w1 = u + du, v + dv, w + dw
        if not self.on_blocks:
            um, vm, wm = u + 0.5 * du, v + 0.5 * dv, w + 0.5 * dw
            # The disturbance's force acts at the centre of mass.
            energy["disturbance"] += (fx * (um - wm * cy) + fy * (vm + wm * cx) + mz * wm) * h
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
