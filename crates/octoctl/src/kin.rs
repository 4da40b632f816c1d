//! `octoctl kin`: inverse and forward kinematics of one leg, with Jacobians.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, Subcommand, ValueEnum};
use octopus_kinematics::{Mat3, Vec3};
use octopus_robot::RobotDescription;

use crate::outcome::{Exit, Failure};

/// Arguments of `octoctl kin`.
#[derive(Debug, Args)]
pub struct KinArgs {
    /// Robot description (default: the built-in config/octopus3.toml).
    #[arg(long, global = true)]
    config: Option<PathBuf>,
    #[command(subcommand)]
    op: KinOp,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Frame {
    /// The body frame B (x right, y up, z backward).
    Body,
    /// The leg frame L of the chosen leg.
    Leg,
}

#[derive(Debug, Subcommand)]
enum KinOp {
    /// Foot position → actuator lengths.
    Ik {
        /// Leg name (LF…RR) or number (1–6).
        #[arg(long)]
        leg: String,
        /// Frame of the foot position.
        #[arg(long, value_enum, default_value = "body")]
        frame: Frame,
        /// Foot x (m).
        #[arg(allow_negative_numbers = true)]
        x: f64,
        /// Foot y (m).
        #[arg(allow_negative_numbers = true)]
        y: f64,
        /// Foot z (m).
        #[arg(allow_negative_numbers = true)]
        z: f64,
    },
    /// Actuator lengths → foot position.
    Fk {
        /// Leg name (LF…RR) or number (1–6).
        #[arg(long)]
        leg: String,
        /// Actuator 1 length (m).
        l1: f64,
        /// Actuator 2 length (m).
        l2: f64,
        /// Actuator 3 length (m).
        l3: f64,
    },
}

/// Runs `octoctl kin`, printing to `out`: text, or with `json` one JSON
/// object (keys in docs/kinematics.md) whose numbers are full f64
/// precision (serde_json writes the shortest representation that reads
/// back to the same f64).
pub fn run(args: &KinArgs, json: bool, out: &mut impl Write) -> Result<()> {
    let robot = match &args.config {
        Some(p) => RobotDescription::load(p)?,
        None => RobotDescription::octopus3(),
    };
    let body = robot.body_kinematics();
    let (leg_name, idx, pose, lengths, foot_leg) = match &args.op {
        KinOp::Ik {
            leg,
            frame,
            x,
            y,
            z,
        } => {
            let d = find(&robot, leg)?;
            let i = d.number as usize - 1;
            let p = Vec3::new(*x, *y, *z);
            let p_leg = match frame {
                Frame::Body => body.mounting(i).to_leg(&p),
                Frame::Leg => p,
            };
            let sol = body.leg(i).inverse(&p_leg).map_err(|e| {
                no_solution(format!(
                    "leg {} ({}): no inverse kinematics: {e}",
                    d.number, d.name
                ))
            })?;
            (d.name.clone(), i, sol.pose, sol.lengths_m, p_leg)
        }
        KinOp::Fk { leg, l1, l2, l3 } => {
            let d = find(&robot, leg)?;
            let i = d.number as usize - 1;
            let l = Vec3::new(*l1, *l2, *l3);
            let sol = body.leg(i).forward(&l, None).map_err(|e| {
                no_solution(format!(
                    "leg {} ({}): no forward kinematics: {e}",
                    d.number, d.name
                ))
            })?;
            (d.name.clone(), i, sol.pose, l, sol.foot_m)
        }
    };
    let jac = body
        .leg(idx)
        .jacobians(&pose)
        .with_context(|| format!("leg {}: Jacobian", idx + 1))?;
    // The foot asked for is printed as given (not through a round trip of
    // the frame change).
    let foot_body = match &args.op {
        KinOp::Ik {
            frame: Frame::Body,
            x,
            y,
            z,
            ..
        } => Vec3::new(*x, *y, *z),
        _ => body.mounting(idx).to_body(&foot_leg),
    };
    if json {
        let frame = match &args.op {
            KinOp::Ik { frame, .. } => match frame {
                Frame::Body => "body",
                Frame::Leg => "leg",
            },
            KinOp::Fk { .. } => "lengths",
        };
        let v = serde_json::json!({
            "leg": idx + 1,
            "leg_name": leg_name,
            "frame": frame,
            "lengths_m": xyz(&lengths),
            "foot_leg_m": xyz(&foot_leg),
            "foot_body_m": xyz(&foot_body),
            "u1_angles_deg": [pose.alpha_rad.to_degrees(), pose.beta_rad.to_degrees()],
            "velocity_jacobian": rows(&jac.ik),
            "force_jacobian": rows(&jac.force),
        });
        writeln!(out, "{v}")?;
        return Ok(());
    }
    writeln!(out, "leg {} ({leg_name})", idx + 1)?;
    writeln!(
        out,
        "lengths   l1 {:.6}  l2 {:.6}  l3 {:.6} m",
        lengths.x, lengths.y, lengths.z
    )?;
    writeln!(out, "foot (L)  {}", vec(&foot_leg))?;
    writeln!(out, "foot (B)  {}", vec(&foot_body))?;
    writeln!(
        out,
        "U1 angles alpha {:.4} deg  beta {:.4} deg",
        pose.alpha_rad.to_degrees(),
        pose.beta_rad.to_degrees()
    )?;
    mat(out, "dl/dp (velocity Jacobian, leg frame)", &jac.ik)?;
    mat(
        out,
        "F_foot = J * f_act (force Jacobian, leg frame; f_act > 0 pushes, F_foot is ground on foot)",
        &jac.force,
    )?;
    Ok(())
}

/// A foot or lengths the leg cannot reach (exit 1, code `no_solution`).
fn no_solution(message: String) -> Failure {
    Failure::new(Exit::Refused, "no_solution", "kin", message)
}

fn xyz(v: &Vec3) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// A 3 x 3 matrix as its rows.
fn rows(m: &Mat3) -> [[f64; 3]; 3] {
    [0, 1, 2].map(|r| [m[(r, 0)], m[(r, 1)], m[(r, 2)]])
}

fn find<'a>(robot: &'a RobotDescription, leg: &str) -> Result<&'a octopus_robot::LegDescription> {
    match robot.find_leg(leg) {
        Some(d) => Ok(d),
        None => Err(Failure::new(
            Exit::Refused,
            "unknown_leg",
            "kin",
            format!(
                "no leg {leg:?} in {}: use a name ({}) or a number 1-6",
                robot.source.display(),
                robot
                    .legs
                    .iter()
                    .map(|l| l.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        )
        .into()),
    }
}

fn vec(v: &Vec3) -> String {
    format!("({:.6}, {:.6}, {:.6}) m", v.x, v.y, v.z)
}

fn mat(out: &mut impl Write, title: &str, m: &Mat3) -> Result<()> {
    writeln!(out, "{title}:")?;
    for r in 0..3 {
        writeln!(
            out,
            "  [{:>11.6} {:>11.6} {:>11.6}]",
            m[(r, 0)],
            m[(r, 1)],
            m[(r, 2)]
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    fn run_cli(args: &[&str]) -> Result<String> {
        let cli = crate::Cli::try_parse_from(args)?;
        let crate::Command::Kin(k) = cli.command else {
            anyhow::bail!("not a kin command");
        };
        let mut out = Vec::new();
        run(&k, cli.json, &mut out)?;
        Ok(String::from_utf8(out)?)
    }

    #[test]
    fn ik_prints_the_published_standing_lengths() {
        let out = run_cli(&[
            "octoctl", "kin", "ik", "--leg", "LF", "-0.3", "-0.85", "-0.65",
        ])
        .unwrap();
        assert!(
            out.contains("l1 0.829115  l2 0.824391  l3 0.864024"),
            "{out}"
        );
    }

    #[test]
    fn fk_inverts_ik() {
        let out = run_cli(&[
            "octoctl", "kin", "fk", "--leg", "2", "0.810581", "0.831345", "0.831345",
        ])
        .unwrap();
        // The lengths are given to 1 µm, so the foot matches the standing pose to a few µm.
        let line = out.lines().find(|l| l.starts_with("foot (B)")).unwrap();
        let nums: Vec<f64> = line
            .trim_start_matches("foot (B)  (")
            .trim_end_matches(") m")
            .split(", ")
            .map(|t| t.parse().unwrap())
            .collect();
        for (got, want) in nums.iter().zip([-0.45, -0.85, 0.0]) {
            assert!((got - want).abs() < 5e-6, "{out}");
        }
    }

    #[test]
    fn errors_name_the_leg_and_rule() {
        let e = run_cli(&["octoctl", "kin", "ik", "--leg", "XX", "0", "-0.8", "0"]).unwrap_err();
        assert!(e.to_string().contains("no leg \"XX\""), "{e}");
        let e = run_cli(&["octoctl", "kin", "fk", "--leg", "LF", "0.5", "0.8", "0.8"]).unwrap_err();
        let msg = format!("{e:#}");
        assert!(
            msg.contains("leg 1 (LF)") && msg.contains("actuator 1"),
            "{msg}"
        );
    }
}
