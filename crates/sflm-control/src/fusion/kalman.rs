//! The reference speed: a Kalman filter on the forward speed and acceleration (constant
//! acceleration, white jerk), which the sensors' readings are gated against.

/// The acceleration a reset starts from is this uncertain, m/s² (a tractor's range).
const ACCEL0_SIGMA_MPS2: f64 = 0.5;

/// A Kalman filter on speed and acceleration (constant acceleration, white jerk).
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct SpeedFilter {
    /// `(t_s, v, a, [P00, P01, P11])` once initialised.
    state: Option<(f64, f64, f64, [f64; 3])>,
}

impl SpeedFilter {
    pub(super) fn is_some(&self) -> bool {
        self.state.is_some()
    }

    /// The speed at the last update.
    pub(super) fn speed(&self) -> Option<f64> {
        self.state.map(|(_, v, _, _)| v)
    }

    pub(super) fn reset(&mut self, t_s: f64, v: f64, r: f64) {
        self.state = Some((t_s, v, 0.0, [r, 0.0, ACCEL0_SIGMA_MPS2 * ACCEL0_SIGMA_MPS2]));
    }

    /// State and covariance moved to `t_s` (not backwards) under jerk intensity `q`.
    fn moved(&self, t_s: f64, q: f64) -> Option<(f64, f64, f64, [f64; 3])> {
        self.state.map(|(t0, v, a, [p00, p01, p11])| {
            let dt = (t_s - t0).max(0.0);
            let (dt2, dt3) = (dt * dt, dt * dt * dt);
            (
                t_s.max(t0),
                v + a * dt,
                a,
                [
                    p00 + 2.0 * dt * p01 + dt2 * p11 + q * dt3 / 3.0,
                    p01 + dt * p11 + q * dt2 / 2.0,
                    p11 + q * dt,
                ],
            )
        })
    }

    /// The speed predicted at `t_s` and its variance.
    pub(super) fn predict(&self, t_s: f64, q: f64) -> Option<(f64, f64)> {
        self.moved(t_s, q).map(|(_, v, _, p)| (v, p[0]))
    }

    pub(super) fn update(&mut self, t_s: f64, z: f64, r: f64, q: f64) {
        let Some((t, v, a, [p00, p01, p11])) = self.moved(t_s, q) else {
            return self.reset(t_s, z, r);
        };
        let s = p00 + r;
        let (k0, k1) = (p00 / s, p01 / s);
        let y = z - v;
        self.state = Some((
            t,
            v + k0 * y,
            a + k1 * y,
            [(1.0 - k0) * p00, (1.0 - k0) * p01, p11 - k1 * p01],
        ));
    }
}
