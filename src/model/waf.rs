//! The WAF lens polynomial (paper eq. 19) and its safeguarded inverse.

use super::{check_theta_max, finite, invalid, ModelError, RadialLens};
use std::f64::consts::FRAC_PI_2;

/// Largest magnitude of a WAF coefficient [`WafLens::new`] accepts: far beyond any
/// normalised lens (`r(θmax) = 1`), small enough that `r` and `r′` cannot overflow on
/// `[0, π/2]`.
pub const MAX_COEFFICIENT: f64 = 1e100;

/// A physical wide-angle foveated lens described by its calibrated polynomial
///
/// ```text
/// r(θ)  = a0 θ³ + a1 θ² + a2 θ           (normalised; r_px = rmax · r)
/// r′(θ) = 3 a0 θ² + 2 a1 θ + a2
/// ```
///
/// A polynomial is accepted only if `r′ > 0` on the closed interval `[0, θmax]`, which is
/// decided exactly from the coefficients (the sign of `r′` at both ends and, when the
/// parabola `r′` opens upwards with its vertex inside, the sign of its minimum), not by
/// sampling. The inverse is Newton's method kept inside a bracket by bisection, so that a
/// nearly folding lens (`r′` tiny near θmax) and a near double root, where Cardano's
/// formula loses all precision, still converge to full precision.
#[derive(Debug, Clone, PartialEq)]
pub struct WafLens {
    a: [f64; 3],
    theta_max: f64,
    r_max: f64,
}

/// The exact monotonicity analysis of a WAF polynomial on `[0, θmax]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WafMonotonicity {
    /// Smallest `r′` on `[0, θmax]`.
    pub min_slope: f64,
    /// Where it is attained, radians.
    pub theta_at_min: f64,
    /// First angle in `[0, θmax]` where `r′ ≤ 0`, if any (where the lens folds over).
    pub first_fold: Option<f64>,
}

impl WafLens {
    /// Build and validate from `a = [a0, a1, a2]` and θmax (radians, `0 < θmax < 90°`).
    pub fn new(a: [f64; 3], theta_max: f64) -> Result<Self, ModelError> {
        let theta_max = check_theta_max(theta_max, FRAC_PI_2)?;
        for (name, &ai) in ["a0", "a1", "a2"].iter().zip(&a) {
            finite(name, ai)?;
            if ai.abs() > MAX_COEFFICIENT {
                return Err(invalid(
                    name,
                    ai,
                    format!(
                        "WAF coefficients are limited to ±{MAX_COEFFICIENT:e} (a normalised \
                         polynomial has r(θmax) = 1; beyond the limit r′ overflows)"
                    ),
                ));
            }
        }
        if a[2] <= 0.0 {
            return Err(invalid(
                "a2",
                a[2],
                "a2 = r′(0) is the central magnification and must be > 0",
            ));
        }
        let mono = Self::monotonicity(a, theta_max);
        if let Some(theta) = mono.first_fold {
            return Err(ModelError::NotMonotonic {
                theta_deg: theta.to_degrees(),
                slope: slope(a, theta),
                theta_max_deg: theta_max.to_degrees(),
            });
        }
        let r_max = value(a, theta_max);
        if !(r_max.is_finite() && r_max > 0.0) {
            return Err(invalid(
                "a0",
                a[0],
                "r(θmax) is not a finite positive height",
            ));
        }
        Ok(WafLens {
            a,
            theta_max,
            r_max,
        })
    }

    /// Coefficients `[a0, a1, a2]`.
    pub fn coefficients(&self) -> [f64; 3] {
        self.a
    }

    /// Analyse `r′ = 3a0θ² + 2a1θ + a2` on `[0, θmax]` exactly.
    ///
    /// The minimum of the parabola `r′` on the interval is at an end or, when it opens
    /// upwards with its vertex inside, at the vertex: no sampling. The minimum counts as
    /// positive only when it exceeds the rounding-error bound of its own evaluation
    /// (`4ε` times the sum of the terms' magnitudes), so a polynomial that folds exactly
    /// at a point, but whose rounded r′ there comes out a hair above zero, is rejected.
    pub fn monotonicity(a: [f64; 3], theta_max: f64) -> WafMonotonicity {
        let [a0, a1, a2] = a;
        let bound = |t: f64| {
            4.0 * f64::EPSILON * (a2.abs() + 2.0 * (a1 * t).abs() + 3.0 * (a0 * t * t).abs())
        };
        // (value, where, rounding bound) for each candidate.
        let mut candidates = vec![
            (slope(a, 0.0), 0.0, bound(0.0)),
            (slope(a, theta_max), theta_max, bound(theta_max)),
        ];
        if a0 > 0.0 {
            let vertex = -a1 / (3.0 * a0);
            if vertex > 0.0 && vertex < theta_max {
                // r′(vertex) = a2 − a1²/(3a0), evaluated without cancellation in θ.
                let q = a1 * a1 / (3.0 * a0);
                candidates.push((a2 - q, vertex, 4.0 * f64::EPSILON * (a2.abs() + q)));
            }
        }
        let (min_slope, theta_at_min, _) =
            candidates
                .iter()
                .copied()
                .fold((f64::INFINITY, 0.0, 0.0), |best, c| {
                    if c.0 < best.0 {
                        c
                    } else {
                        best
                    }
                });
        let certified = candidates.iter().all(|&(v, _, b)| v > b);
        let first_fold = if certified {
            None
        } else {
            Some(first_nonpositive(a, theta_max).unwrap_or(theta_at_min))
        };
        WafMonotonicity {
            min_slope,
            theta_at_min,
            first_fold,
        }
    }
}

fn value(a: [f64; 3], theta: f64) -> f64 {
    theta * (a[2] + theta * (a[1] + theta * a[0]))
}

fn slope(a: [f64; 3], theta: f64) -> f64 {
    a[2] + theta * (2.0 * a[1] + theta * 3.0 * a[0])
}

/// The smallest θ in `[0, θmax]` with `r′(θ) ≤ 0`: the smaller root of the quadratic
/// `r′` in the interval, by the cancellation-free quadratic formula; `None` when rounding
/// leaves no root inside although r′ is not certified positive.
fn first_nonpositive(a: [f64; 3], theta_max: f64) -> Option<f64> {
    let (qa, qb, qc) = (3.0 * a[0], 2.0 * a[1], a[2]);
    if qc <= 0.0 {
        return Some(0.0);
    }
    let mut roots: Vec<f64> = Vec::with_capacity(2);
    if qa == 0.0 {
        if qb != 0.0 {
            roots.push(-qc / qb);
        }
    } else {
        let disc = qb * qb - 4.0 * qa * qc;
        if disc >= 0.0 {
            let q = -0.5 * (qb + qb.signum() * disc.sqrt());
            if q != 0.0 {
                roots.push(q / qa);
                roots.push(qc / q);
            } else {
                roots.push(0.0);
            }
        }
    }
    roots
        .into_iter()
        .filter(|t| *t >= 0.0 && *t <= theta_max)
        .reduce(f64::min)
}

impl RadialLens for WafLens {
    fn name(&self) -> &'static str {
        "waf"
    }

    fn theta_max(&self) -> f64 {
        self.theta_max
    }

    fn r_in_fov(&self, theta: f64) -> f64 {
        value(self.a, theta)
    }

    fn r_max(&self) -> f64 {
        self.r_max
    }

    fn dr_dtheta_in_fov(&self, theta: f64) -> f64 {
        slope(self.a, theta)
    }

    /// Safeguarded Newton (`rtsafe`): keep a bracket `[lo, hi]` with `r(lo) ≤ r ≤ r(hi)`;
    /// take the Newton step when it stays strictly inside the bracket and at least halves
    /// the previous step, a bisection step otherwise. Since `r′ > 0` on the interval the
    /// bracket always exists and the iteration converges to the float nearest the root.
    fn theta_in_fov(&self, r: f64) -> f64 {
        if r <= 0.0 {
            return 0.0;
        }
        if r >= self.r_max {
            return self.theta_max;
        }
        let (mut lo, mut hi) = (0.0_f64, self.theta_max);
        // r/a2 is the exact small-r asymptote; the chord is better far out. Both lie in
        // the bracket after clamping.
        let mut theta = (r / self.a[2])
            .min(r / self.r_max * self.theta_max)
            .clamp(lo, hi);
        let mut step_old = hi - lo;
        let mut step = step_old;
        for _ in 0..2000 {
            let f = value(self.a, theta) - r;
            if f == 0.0 {
                return theta;
            }
            if f < 0.0 {
                lo = theta;
            } else {
                hi = theta;
            }
            let d = slope(self.a, theta);
            let newton = theta - f / d;
            let take_newton =
                d > 0.0 && newton > lo && newton < hi && (f / d).abs() * 2.0 <= step_old.abs();
            step_old = step;
            let next = if take_newton {
                step = f / d;
                newton
            } else {
                step = 0.5 * (hi - lo);
                lo + step
            };
            if next == theta || hi - lo <= f64::EPSILON * hi {
                return next;
            }
            theta = next;
            if step.abs() <= 1e-17 * theta.max(f64::MIN_POSITIVE) {
                return theta;
            }
        }
        theta
    }
}
