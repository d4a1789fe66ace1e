//! Project tasks: `cargo xtask <task>`; `cargo xtask --help` prints them
//! (`TASKS` below).

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};

mod package;
mod setup;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

fn run(cmd: &mut Command) -> Result<(), String> {
    eprintln!("+ {}", describe(cmd));
    let status = cmd
        .status()
        .map_err(|e| format!("cannot start {}: {e}", describe(cmd)))?;
    if status.success() {
        Ok(())
    } else {
        Err(format!("`{}` failed ({status})", describe(cmd)))
    }
}

/// Runs a test command, echoing its output, and adds up the passed and
/// failed counts its runner reports (cargo test's `test result:` lines,
/// pytest's closing line).
fn run_counted(cmd: &mut Command, totals: &mut (u64, u64)) -> Result<(), String> {
    use std::io::{BufRead, BufReader};
    eprintln!("+ {}", describe(cmd));
    let mut child = cmd
        .stdout(std::process::Stdio::piped())
        .spawn()
        .map_err(|e| format!("cannot start {}: {e}", describe(cmd)))?;
    for line in BufReader::new(child.stdout.take().unwrap()).lines() {
        let line = line.map_err(|e| e.to_string())?;
        println!("{line}");
        let count = |word: &str| -> u64 {
            let words: Vec<&str> = line
                .split([' ', ',', ';'])
                .filter(|w| !w.is_empty())
                .collect();
            words
                .windows(2)
                .find(|w| w[1] == word)
                .and_then(|w| w[0].parse().ok())
                .unwrap_or(0)
        };
        let pytest_summary =
            line.contains(" in ") && (line.contains(" passed") || line.contains(" failed"));
        if line.starts_with("test result:") || pytest_summary {
            totals.0 += count("passed");
            totals.1 += count("failed");
        }
    }
    let status = child.wait().map_err(|e| e.to_string())?;
    if status.success() {
        Ok(())
    } else {
        Err(format!("`{}` failed ({status})", describe(cmd)))
    }
}

fn describe(cmd: &Command) -> String {
    let mut s = cmd.get_program().to_string_lossy().into_owned();
    for a in cmd.get_args() {
        s.push(' ');
        s.push_str(&a.to_string_lossy());
    }
    s
}

fn cargo() -> Command {
    let mut c = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()));
    c.current_dir(root());
    c
}

/// The Python virtual environment with the pinned test and demo dependencies.
fn venv() -> Result<PathBuf, String> {
    let dir = root().join(".venv");
    let python = dir.join("bin/python");
    let req = root().join("tests/requirements.txt");
    let stamp = dir.join(".requirements");
    let wanted = std::fs::read_to_string(&req).map_err(|e| format!("{}: {e}", req.display()))?;
    // The venv's own interpreter must run and be one the pins support (a
    // venv left by another Python, or a broken one, is made again).
    let version = |p: &Path| {
        Command::new(p)
            .arg("--version")
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).into_owned())
            .unwrap_or_default()
    };
    let usable = setup::python_is_supported(&version(&python));
    if usable && std::fs::read_to_string(&stamp).ok().as_deref() == Some(wanted.as_str()) {
        return Ok(python);
    }
    if !usable {
        let system = version(Path::new("python3"));
        if !setup::python_is_supported(&system) {
            return Err(format!(
                "python3 is {:?}; the tests need Python 3.11 or newer",
                system.trim()
            ));
        }
        run(Command::new("python3")
            .args(["-m", "venv", "--clear"])
            .arg(&dir))
        .map_err(|e| {
            format!("{e}\n  (the Python venv module is needed: apt-get install python3-venv)")
        })?;
    }
    run(Command::new(&python)
        .args([
            "-m",
            "pip",
            "install",
            "--quiet",
            "--disable-pip-version-check",
            "-r",
        ])
        .arg(&req))?;
    std::fs::write(&stamp, wanted).map_err(|e| e.to_string())?;
    Ok(python)
}

fn apt_install(package: &str) -> Result<(), String> {
    let is_root = Command::new("id")
        .arg("-u")
        .output()
        .map(|o| o.stdout == b"0\n")
        .unwrap_or(false);
    let apt = |args: &[&str]| {
        let mut c = if is_root {
            Command::new("apt-get")
        } else {
            let mut c = Command::new("sudo");
            c.arg("apt-get");
            c
        };
        c.args(args).env("DEBIAN_FRONTEND", "noninteractive");
        run(&mut c)
    };
    apt(&["update", "-qq"])
        .and_then(|_| apt(&["install", "-y", "-qq", package]))
        .map_err(|e| format!("{e}\n  (could not install Debian's {package}: install it by hand)"))
}

/// bindgen in the `fmi` crate loads libclang at run time (clang-sys) and
/// needs clang's builtin headers; install Debian's libclang-dev when no
/// usable one is where clang-sys looks.
fn ensure_libclang() -> Result<(), String> {
    let prefix = Command::new("llvm-config")
        .arg("--prefix")
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).into_owned());
    let dirs = setup::clang_sys_directories(prefix.as_deref());
    let path = std::env::var("LIBCLANG_PATH").ok();
    match setup::libclang(path.as_deref(), &dirs, &setup::Disk) {
        setup::Libclang::Found(lib) => {
            eprintln!("libclang: {}", lib.display());
            Ok(())
        }
        setup::Libclang::BadPath(why) => Err(why),
        setup::Libclang::Install => {
            apt_install("libclang-dev")?;
            let dirs = setup::clang_sys_directories(prefix.as_deref());
            match setup::libclang(None, &dirs, &setup::Disk) {
                setup::Libclang::Found(_) => Ok(()),
                _ => Err(
                    "libclang-dev is installed, but no usable libclang is where clang-sys looks"
                        .into(),
                ),
            }
        }
    }
}

fn have(program: &str) -> bool {
    Command::new("sh")
        .args(["-c", &format!("command -v {program} >/dev/null 2>&1")])
        .status()
        .map(|s| s.success())
        .unwrap_or(false)
}

/// valgrind memcheck over instantiate/step/state/serialize/free cycles,
/// and over loading and unloading the shared library.
fn leak_check() -> Result<(), String> {
    if !have("valgrind") {
        apt_install("valgrind")?;
    }
    run(cargo().args([
        "build",
        "--release",
        "--quiet",
        "--lib",
        "--example",
        "cycles",
        "--example",
        "reload",
    ]))?;
    let release = target_dir().join("release");
    let memcheck = |exe: &str, args: &[&std::ffi::OsStr]| {
        run(Command::new("valgrind")
            .args([
                "--quiet",
                "--leak-check=full",
                "--show-leak-kinds=definite,indirect",
                "--errors-for-leak-kinds=definite,indirect",
                "--error-exitcode=1",
            ])
            .arg(release.join("examples").join(exe))
            .args(args))
        .map_err(|e| format!("{e}\n  (valgrind found leaks or memory errors: {exe})"))
    };
    memcheck("cycles", &["20".as_ref()])?;
    let lib = release.join("libdht.so");
    memcheck("reload", &[lib.as_os_str(), "4".as_ref()])
}

const CARGO_FUZZ_VERSION: &str = "0.13.2";

/// Runs both fuzz targets for `seconds` each; returns (target, runs) pairs.
fn fuzz(seconds: u64) -> Result<Vec<(String, String)>, String> {
    let installed = cargo()
        .args(["fuzz", "--version"])
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).into_owned())
        .unwrap_or_default();
    if !setup::is_cargo_fuzz(&installed, CARGO_FUZZ_VERSION) {
        run(cargo().args([
            "install",
            "--quiet",
            "--locked",
            "--force",
            "cargo-fuzz",
            "--version",
            CARGO_FUZZ_VERSION,
        ]))?;
    }
    let corpus = root().join("fuzz/corpus/deserialize_state");
    run(cargo()
        .args(["run", "--quiet", "--example", "state_seed", "--"])
        .arg(&corpus))?;
    let mut report = Vec::new();
    for target in ["deserialize_state", "fmi_calls"] {
        let mut c = cargo();
        // cargo fuzz needs nightly flags (sanitizers); the stable toolchain
        // accepts them with RUSTC_BOOTSTRAP, as this workplace has no nightly.
        c.current_dir(root().join("fuzz"))
            .env("RUSTC_BOOTSTRAP", "1")
            .args([
                "fuzz",
                "run",
                target,
                "--",
                &format!("-max_total_time={seconds}"),
                // One input may take at most 10 s (libFuzzer's default is
                // 20 min): a call sequence that hangs the FMU is a failure.
                "-timeout=10",
                "-print_final_stats=1",
            ])
            .stderr(std::process::Stdio::piped());
        eprintln!("+ {}", describe(&c));
        let out = c.output().map_err(|e| e.to_string())?;
        let log = String::from_utf8_lossy(&out.stderr);
        let runs = log
            .lines()
            .find_map(|l| l.strip_prefix("Done ").map(|r| r.to_owned()))
            .unwrap_or_else(|| "?".into());
        if !out.status.success() {
            // The panic's message comes before the sanitizer's long stack
            // trace, the failing input's name after it: both are needed.
            let lines: Vec<&str> = log.lines().collect();
            let panic: Vec<&str> = lines
                .iter()
                .position(|l| l.contains("panicked at"))
                .map(|i| lines[i..lines.len().min(i + 4)].to_vec())
                .unwrap_or_default();
            let tail = &lines[lines.len().saturating_sub(30)..];
            return Err(format!(
                "fuzz target {target} found a crash:\n{}\n...\n{}",
                panic.join("\n"),
                tail.join("\n")
            ));
        }
        eprintln!("fuzz {target}: {runs}, no crash");
        report.push((target.to_owned(), runs));
    }
    Ok(report)
}

fn target_dir() -> PathBuf {
    std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join("target"))
}

/// Builds the library, packages the four FMUs and the SSP, and returns the
/// digital FMU's path (the product's main FMU, which the tests take from
/// DHT_FMU; the others are beside it).
fn task_fmu() -> Result<PathBuf, String> {
    run(cargo().args([
        "build",
        "--release",
        "--package",
        "digital-hydrostatic-transmission",
        "--lib",
    ]))?;
    let fmus = package::write_fmus(&root())?;
    for f in &fmus {
        eprintln!("wrote {}", f.display());
    }
    Ok(fmus[0].clone())
}

fn task_demo(extra: &[String]) -> Result<(), String> {
    let fmu = task_fmu()?;
    let python = venv()?;
    let mut c = Command::new(python);
    c.current_dir(root())
        .arg("scripts/demo.py")
        .arg(&fmu)
        .args(extra);
    run(&mut c)
}

/// The efficiency study: the FMUs, then `python -m study` in the venv,
/// which runs its sweep on Dask (a local cluster unless --scheduler).
fn task_study(extra: &[String]) -> Result<(), String> {
    task_fmu()?;
    let python = venv()?;
    let mut c = Command::new(python);
    c.current_dir(root()).args(["-m", "study"]).args(extra);
    run(&mut c)
}

/// The coupled drive through the project's own master, and the
/// co-simulation's convergence against the monolithic reference.
fn task_drivetrain(extra: &[String]) -> Result<(), String> {
    task_fmu()?;
    let python = venv()?;
    let mut c = Command::new(python);
    c.current_dir(root())
        .args(["-m", "cosim.drive"])
        .args(extra);
    run(&mut c)
}

fn task_test() -> Result<(), String> {
    ensure_libclang()?;
    run(cargo().args(["fmt", "--all", "--check"]))?;
    run(cargo().args([
        "clippy",
        "--workspace",
        "--all-targets",
        "--quiet",
        "--",
        "-D",
        "warnings",
    ]))?;
    let mut totals = (0, 0);
    run_counted(
        cargo().args([
            "test",
            "--workspace",
            "--exclude",
            "fmi-import-check",
            "--quiet",
        ]),
        &mut totals,
    )?;
    let fmu = task_fmu()?;
    let python = venv()?;
    let traces = root().join("target/importer-traces");
    std::fs::create_dir_all(&traces).map_err(|e| e.to_string())?;
    let mut c = Command::new(&python);
    c.current_dir(root())
        .args([
            "-m",
            "pytest",
            "tests/python",
            "-q",
            "-p",
            "no:cacheprovider",
        ])
        .env("DHT_FMU", &fmu)
        .env("DHT_TRACES", &traces);
    run_counted(&mut c, &mut totals)?;
    run_counted(
        cargo()
            .args(["test", "--package", "fmi-import-check", "--quiet"])
            .env("DHT_FMU", &fmu)
            .env("DHT_TRACES", &traces),
        &mut totals,
    )?;
    leak_check()?;
    eprintln!("valgrind memcheck: no leaks, no memory errors");
    fuzz(20)?;
    // One closing line that sums up every runner above.
    println!("{} passed, {} failed", totals.0, totals.1);
    Ok(())
}

/// The benchmarks: criterion's, then the table (with the scipy reference
/// timed in the venv), printed and written to target/bench/table.md.
fn task_bench(extra: &[String]) -> Result<(), String> {
    // Refused here, where the options are read, before the build: the
    // table bench would ignore one it does not know.
    if let Some(a) = extra
        .iter()
        .find(|a| *a != "--quick" && *a != "--table-only")
    {
        return Err(format!(
            "cargo xtask bench takes --quick and --table-only, not `{a}`"
        ));
    }
    let fmu = task_fmu()?;
    let python = venv()?;
    if !extra.iter().any(|a| a == "--table-only") {
        run(cargo()
            .args(["bench", "--quiet", "--bench", "fmu"])
            .env("DHT_FMU", &fmu))?;
    }
    let mut c = cargo();
    c.args(["bench", "--quiet", "--bench", "table", "--"])
        .args(extra.iter().filter(|a| *a != "--table-only"))
        .env("DHT_FMU", &fmu)
        .env("DHT_PYTHON", &python);
    run(&mut c)?;
    // The coupled drive (controller, transmission, drivetrain) through the
    // project's own master: the CPU per simulated second, the FMUs' share
    // and the master's.
    let out = target_dir().join("bench/drive");
    let mut d = Command::new(&python);
    d.current_dir(root())
        .args(["-m", "cosim.drive", "--no-convergence", "--out"])
        .arg(&out);
    run(&mut d)?;
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("drive.json")).map_err(|e| e.to_string())?,
    )
    .map_err(|e| e.to_string())?;
    let ms = |k: &str| summary[k].as_f64().unwrap_or(f64::NAN);
    let line = format!(
        "\nCoupled drive (fmu/DriveSystem.ssp's three FMUs, 42 s, Gauss-Seidel with input extrapolation at 1 ms, cosim.master): CPU per simulated second {:.1} ms in the FMUs, {:.1} ms in the master (Python).\n",
        ms("CPU per simulated s, FMUs (ms)"),
        ms("CPU per simulated s, master (ms)")
    );
    print!("{line}");
    let table = target_dir().join("bench/table.md");
    let mut md = std::fs::read_to_string(&table).map_err(|e| e.to_string())?;
    md.push_str(&line);
    std::fs::write(&table, md).map_err(|e| e.to_string())
}

/// The tasks, as `cargo xtask --help` prints them.
const TASKS: &str = "\
usage: cargo xtask <task> [options]

  fmu         build the release library and package the four FMUs
              (DigitalHydrostaticTransmission, HydrostaticTransmission, Drivetrain,
              DriveController) and fmu/DriveSystem.ssp
  demo        build the FMU, simulate the paper's start-up through fmpy, write a CSV,
              a PNG and a summary (out/); options go to scripts/demo.py:
              [--out DIR] [--stop-time S] [--pump-speed RAD_S] [--load N_M]
  test        everything CI checks, with its own set-up (Debian packages, Python venv,
              cargo-fuzz)
  fuzz        run the fuzz targets longer by hand: fuzz [SECONDS each, default 600]
  bench       criterion benchmarks and the cost/accuracy table (target/bench/table.md):
              [--quick] [--table-only]
  study       build the FMUs and run the efficiency study of the strategies
              (out/study/report.md); options go to `python -m study`:
              [--quick] [--scheduler ADDR] [--workers N] [--draws N] [--out DIR]
  drivetrain  build the FMUs, run the coupled drive and the convergence study
              (out/drivetrain/); options go to `python -m cosim.drive`:
              [--out DIR] [--step H] [--quick] [--no-convergence]
";

/// A task that takes no options refuses any, rather than run without them
/// (`test --quick` would start the whole suite).
fn no_options(task: &str, extra: &[String]) -> Result<(), String> {
    match extra.first() {
        None => Ok(()),
        Some(a) => Err(format!(
            "`cargo xtask {task}` takes no options, not `{a}` (cargo xtask --help)"
        )),
    }
}

/// fuzz's one optional argument: whole seconds per target, at least 1 (0
/// would mean no limit to libFuzzer).
fn fuzz_seconds(extra: &[String]) -> Result<u64, String> {
    match extra {
        [] => Ok(600),
        [s] => s.parse::<u64>().ok().filter(|&n| n >= 1).ok_or(format!(
            "cargo xtask fuzz SECONDS: a whole number of seconds of at least 1, not `{s}`"
        )),
        [_, a, ..] => Err(format!(
            "cargo xtask fuzz takes one argument, SECONDS; not `{a}`"
        )),
    }
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let extra = args.get(1..).unwrap_or(&[]);
    let r = match args.first().map(String::as_str) {
        Some("--help" | "-h" | "help") => {
            print!("{TASKS}");
            return ExitCode::SUCCESS;
        }
        Some("fmu") => no_options("fmu", extra).and_then(|_| task_fmu().map(|_| ())),
        Some("demo") => task_demo(extra),
        Some("test") => no_options("test", extra).and_then(|_| task_test()),
        Some("bench") => task_bench(extra),
        Some("study") => task_study(extra),
        Some("drivetrain") => task_drivetrain(extra),
        Some("fuzz") => fuzz_seconds(extra).and_then(|secs| {
            fuzz(secs).map(|r| {
                for (t, runs) in r {
                    println!("{t}: {runs}, no crash");
                }
            })
        }),
        Some(other) => Err(format!("unknown task `{other}`\n{TASKS}")),
        None => Err(format!("no task given\n{TASKS}")),
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(a: &[&str]) -> Vec<String> {
        a.iter().map(|s| s.to_string()).collect()
    }

    /// `fuzz abc` ran 600 s a target and `fuzz 0` without a limit; `fmu
    /// --bogus` and `test --anything` ran as if nothing were wrong.
    #[test]
    fn bad_task_arguments_are_refused() {
        assert_eq!(fuzz_seconds(&[]), Ok(600));
        assert_eq!(fuzz_seconds(&args(&["20"])), Ok(20));
        for bad in [&["abc"][..], &["0"], &["-1"], &["10", "20"]] {
            assert!(fuzz_seconds(&args(bad)).is_err(), "{bad:?}");
        }
        assert!(no_options("fmu", &[]).is_ok());
        assert!(no_options("test", &args(&["--quick"])).is_err());
    }
}
