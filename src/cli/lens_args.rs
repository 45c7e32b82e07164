//! `--lens LENS` and the lens flags shared by every command that takes a lens.

use anyhow::{bail, Context, Result};
use clap::Args;
use fovea::model::paper::{FIG4_DEG, FIG8_DEG};
use fovea::model::{Lens, LensKind, LensSpec};

/// The synthetic WAF polynomial shipped in `calib/example-waf.ron` (θmax = 60°).
pub const EXAMPLE_WAF: [f64; 3] = [0.2646, -1.2751, 2.0];

/// A lens chosen on the command line. Defaults are the paper's: θmax = 60°; AdWAF and LP
/// use the boundaries of Fig. 4 (θ0 = 9.826°, θ1 = 19.107°, θ2 = 34.715°), the K lens those
/// of Fig. 8 (θ0 = 2.584°, θ1 = 20°), the WAF lens the synthetic example polynomial.
#[derive(Debug, Clone, Args)]
pub struct LensArgs {
    /// Lens model: adwaf, lp, fe, phc, waf or klens.
    #[arg(long, value_parser = parse_kind)]
    pub lens: LensKind,
    /// Fovea boundary θ0, degrees (adwaf, lp, klens).
    #[arg(long, allow_hyphen_values = true)]
    pub theta0: Option<f64>,
    /// Boundary θ1, degrees (adwaf: end of the para-fovea; klens: end of the log part).
    #[arg(long, allow_hyphen_values = true)]
    pub theta1: Option<f64>,
    /// Boundary θ2, degrees (adwaf: end of the near-periphery).
    #[arg(long, allow_hyphen_values = true)]
    pub theta2: Option<f64>,
    /// Half field of view θmax, degrees (every lens; default 60).
    #[arg(long = "theta-max", allow_hyphen_values = true)]
    pub theta_max: Option<f64>,
    /// AdWAF scale factors C0,C1,C2,C3 (default 1,1,1,1).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, num_args = 1)]
    pub c: Option<Vec<f64>>,
    /// WAF polynomial A0,A1,A2 of r = a0 θ³ + a1 θ² + a2 θ (θ in radians).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, num_args = 1)]
    pub waf: Option<Vec<f64>>,
    /// K lens fovea focal length (default: the one that makes the slope continuous at θ0).
    #[arg(long, allow_hyphen_values = true)]
    pub fk1: Option<f64>,
}

fn parse_kind(s: &str) -> Result<LensKind, String> {
    LensKind::parse(s).ok_or_else(|| {
        let names: Vec<&str> = LensKind::ALL.iter().map(|k| k.name()).collect();
        format!("unknown lens '{s}': expected one of {}", names.join(", "))
    })
}

fn fixed<const N: usize>(flag: &str, values: &[f64]) -> Result<[f64; N]> {
    values.try_into().ok().with_context(|| {
        format!(
            "--{flag} takes exactly {N} comma-separated numbers, got {}",
            values.len()
        )
    })
}

impl LensArgs {
    /// The flags given, by name, with whether the lens takes them.
    fn check_flags(&self) -> Result<()> {
        let given = [
            ("theta0", self.theta0.is_some()),
            ("theta1", self.theta1.is_some()),
            ("theta2", self.theta2.is_some()),
            ("c", self.c.is_some()),
            ("waf", self.waf.is_some()),
            ("fk1", self.fk1.is_some()),
        ];
        let takes: &[&str] = match self.lens {
            LensKind::Adwaf => &["theta0", "theta1", "theta2", "c"],
            LensKind::Lp => &["theta0"],
            LensKind::Fe | LensKind::Phc => &[],
            LensKind::Waf => &["waf"],
            LensKind::Klens => &["theta0", "theta1", "fk1"],
        };
        for (flag, present) in given {
            if present && !takes.contains(&flag) {
                let accepted: Vec<String> = takes
                    .iter()
                    .map(|f| format!("--{}", f))
                    .chain(std::iter::once("--theta-max".to_string()))
                    .collect();
                bail!(
                    "--lens {} does not take --{flag} (it takes {})",
                    self.lens,
                    accepted.join(", ")
                );
            }
        }
        Ok(())
    }

    /// The lens description these flags make.
    pub fn spec(&self) -> Result<LensSpec> {
        self.check_flags()?;
        let theta_max_deg = self.theta_max.unwrap_or(FIG4_DEG[3]);
        let [f4_t0, f4_t1, f4_t2, _] = FIG4_DEG;
        let [f8_t0, f8_t1, _, _] = FIG8_DEG;
        Ok(match self.lens {
            LensKind::Adwaf => LensSpec::AdWaf {
                theta0_deg: self.theta0.unwrap_or(f4_t0),
                theta1_deg: self.theta1.unwrap_or(f4_t1),
                theta2_deg: self.theta2.unwrap_or(f4_t2),
                theta_max_deg,
                c: match &self.c {
                    Some(c) => fixed::<4>("c", c)?,
                    None => [1.0; 4],
                },
            },
            LensKind::Lp => LensSpec::Lp {
                theta0_deg: self.theta0.unwrap_or(f4_t0),
                theta_max_deg,
            },
            LensKind::Fe => LensSpec::Fe { theta_max_deg },
            LensKind::Phc => LensSpec::Phc { theta_max_deg },
            LensKind::Waf => LensSpec::Waf {
                theta_max_deg,
                a: match &self.waf {
                    Some(a) => fixed::<3>("waf", a)?,
                    None => EXAMPLE_WAF,
                },
            },
            LensKind::Klens => LensSpec::K {
                theta0_deg: self.theta0.unwrap_or(f8_t0),
                theta1_deg: self.theta1.unwrap_or(f8_t1),
                theta_max_deg,
                fk1: self.fk1,
            },
        })
    }

    /// Build (and validate) the lens.
    pub fn build(&self) -> Result<(LensSpec, Lens)> {
        let spec = self.spec()?;
        let lens = spec
            .build()
            .with_context(|| format!("invalid --lens {} parameters", self.lens))?;
        Ok((spec, lens))
    }
}
