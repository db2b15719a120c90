//! `deploy/generate.sbatch` on a real Slurm: the test starts munge, slurmctld and slurmd (Debian's
//! `slurm-wlm` packages) as a one-node cluster with its own `slurm.conf`, ports and munge key in a temporary
//! folder, submits the script unchanged as a 3-task array (its dependent merge included), cancels one task
//! with `scancel` after its first scene, requeues it, and checks that the merged set is byte-identical to an
//! unsharded `generate` of the same seed and count. Every daemon it started is stopped, also when it fails.
//! Skipped, with a message, where the packages are missing or the user is not root; under `CI` that fails.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

const COUNT: u64 = 6;
const SEED: &str = "31";
const TASKS: u64 = 3;
/// The whole test's bound: three scenes per core on a 2-core machine take about 2 minutes.
const TIMEOUT: Duration = Duration::from_secs(900);

const PROGRAMS: [&str; 9] =
    ["munged", "slurmctld", "slurmd", "sbatch", "squeue", "scancel", "scontrol", "sinfo", "hostname"];

fn on_path(program: &str) -> bool {
    std::env::var_os("PATH").is_some_and(|p| std::env::split_paths(&p).any(|d| d.join(program).is_file()))
        || ["/usr/sbin", "/sbin"].iter().any(|d| Path::new(d).join(program).is_file())
}

fn program(name: &str) -> PathBuf {
    for d in ["/usr/sbin", "/sbin"] {
        let p = Path::new(d).join(name);
        if p.is_file() {
            return p;
        }
    }
    PathBuf::from(name)
}

/// Why the test cannot run here, if it cannot.
fn missing_requirement() -> Option<String> {
    let missing: Vec<&str> = PROGRAMS.iter().copied().filter(|p| !on_path(p)).collect();
    if !missing.is_empty() {
        return Some(format!("{} not found (apt-get install munge slurmctld slurmd slurm-client)", missing.join(", ")));
    }
    let uid = Command::new("id").arg("-u").output().ok().map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string());
    if uid.as_deref() != Some("0") {
        return Some("slurmd must run as root to start jobs".into());
    }
    None
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").expect("bind").local_addr().expect("addr").port()
}

/// The daemons of the one-node cluster; dropping it cancels every job and stops them.
struct Cluster {
    dir: PathBuf,
    conf: PathBuf,
    daemons: Vec<(&'static str, Child)>,
}

impl Cluster {
    fn start(dir: &Path) -> Cluster {
        let _ = std::fs::remove_dir_all(dir);
        for sub in ["munge", "state", "spool", "log", "jobs"] {
            std::fs::create_dir_all(dir.join(sub)).expect("cluster folders");
        }
        let mut cluster = Cluster { dir: dir.to_path_buf(), conf: dir.join("slurm.conf"), daemons: Vec::new() };
        // munged insists on a private key and a socket folder only its owner writes to.
        use std::os::unix::fs::PermissionsExt;
        let munge = dir.join("munge");
        std::fs::set_permissions(&munge, std::fs::Permissions::from_mode(0o700)).expect("chmod munge");
        std::fs::write(munge.join("munge.key"), random_key()).expect("munge key");
        std::fs::set_permissions(munge.join("munge.key"), std::fs::Permissions::from_mode(0o600)).expect("chmod key");
        let socket = munge.join("munge.socket");
        cluster.spawn(
            "munged",
            Command::new(program("munged"))
                .args(["--foreground", "--force"])
                .arg(format!("--key-file={}", munge.join("munge.key").display()))
                .arg(format!("--socket={}", socket.display()))
                .arg(format!("--pid-file={}", munge.join("munged.pid").display()))
                .arg(format!("--log-file={}", munge.join("munged.log").display()))
                .arg(format!("--seed-file={}", munge.join("munged.seed").display())),
        );
        wait_for("munge's socket", Duration::from_secs(20), || socket.exists());

        let host = String::from_utf8(run(Command::new("hostname").arg("-s"), "hostname").stdout).expect("utf-8");
        let host = host.trim();
        let user = String::from_utf8(run(Command::new("id").arg("-un"), "id").stdout).expect("utf-8");
        let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
        let d = dir.display();
        let conf = format!(
            "ClusterName=lychee-test\nSlurmctldHost={host}\nSlurmctldPort={}\nSlurmdPort={}\n\
SlurmUser={user}\nSlurmdUser={user}\nAuthType=auth/munge\nAuthInfo=socket={}\nCredType=cred/munge\n\
StateSaveLocation={d}/state\nSlurmdSpoolDir={d}/spool\nSlurmctldPidFile={d}/slurmctld.pid\n\
SlurmdPidFile={d}/slurmd.pid\nSlurmctldLogFile={d}/log/slurmctld.log\nSlurmdLogFile={d}/log/slurmd.log\n\
ProctrackType=proctrack/linuxproc\nTaskPlugin=task/none\nSelectType=select/cons_tres\nSelectTypeParameters=CR_CPU\n\
MpiDefault=none\nReturnToService=2\nSchedulerType=sched/builtin\nJobCompType=jobcomp/none\n\
AccountingStorageType=accounting_storage/none\nJobAcctGatherType=jobacct_gather/none\nSwitchType=switch/none\n\
NodeName={host} CPUs={cpus} State=UNKNOWN\nPartitionName=test Nodes=ALL Default=YES MaxTime=INFINITE State=UP\n",
            free_port(),
            free_port(),
            socket.display(),
            user = user.trim(),
        );
        std::fs::write(&cluster.conf, conf).expect("slurm.conf");
        let conf_path = cluster.conf.clone();
        cluster.spawn("slurmctld", Command::new(program("slurmctld")).args(["-D", "-i", "-f"]).arg(&conf_path));
        cluster.spawn("slurmd", Command::new(program("slurmd")).args(["-D", "-f"]).arg(&conf_path));
        let idle = || {
            let out = cluster.slurm("sinfo").args(["-h", "-o", "%T"]).output();
            out.is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "idle")
        };
        wait_for("the node to be idle", Duration::from_secs(60), idle);
        cluster
    }

    fn spawn(&mut self, name: &'static str, cmd: &mut Command) {
        let log = std::fs::File::create(self.dir.join(format!("log/{name}.out"))).expect("daemon log");
        let child = cmd
            .stdin(Stdio::null())
            .stdout(log.try_clone().expect("log"))
            .stderr(log)
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        self.daemons.push((name, child));
    }

    /// A Slurm client command talking to this cluster only.
    fn slurm(&self, name: &str) -> Command {
        let mut c = Command::new(program(name));
        c.env("SLURM_CONF", &self.conf).current_dir(self.dir.join("jobs"));
        c
    }

    /// The job ids and states in the queue.
    fn queue(&self) -> Vec<(String, String)> {
        let out = run(self.slurm("squeue").args(["-h", "-r", "-o", "%i %T"]), "squeue");
        String::from_utf8_lossy(&out.stdout)
            .lines()
            .filter_map(|l| l.split_once(' ').map(|(a, b)| (a.to_string(), b.to_string())))
            .collect()
    }

    /// The daemons' logs, for a failure message.
    fn logs(&self) -> String {
        let mut text = String::new();
        for dir in ["log", "jobs"] {
            for e in std::fs::read_dir(self.dir.join(dir)).into_iter().flatten().flatten() {
                let body = std::fs::read_to_string(e.path()).unwrap_or_default();
                let tail: Vec<&str> = body.lines().rev().take(15).collect();
                text += &format!("--- {}\n", e.path().display());
                for l in tail.iter().rev() {
                    text += l;
                    text.push('\n');
                }
            }
        }
        text
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        // Jobs first: their steps outlive slurmd.
        let _ = self.slurm("scancel").args(["--full", "--me"]).output();
        let deadline = Instant::now() + Duration::from_secs(20);
        while Instant::now() < deadline && self.slurm("squeue").arg("-h").output().is_ok_and(|o| !o.stdout.is_empty()) {
            std::thread::sleep(Duration::from_millis(200));
        }
        for (name, child) in self.daemons.iter_mut().rev() {
            let _ = Command::new("kill").arg("-TERM").arg(child.id().to_string()).status();
            let stop = Instant::now() + Duration::from_secs(10);
            while Instant::now() < stop && child.try_wait().ok().flatten().is_none() {
                std::thread::sleep(Duration::from_millis(100));
            }
            if child.try_wait().ok().flatten().is_none() {
                eprintln!("{name} did not stop on SIGTERM; killing it");
                let _ = child.kill();
            }
            let _ = child.wait();
        }
    }
}

/// 1024 bytes of the OS's randomness: a munge key must not be guessable, even a test's.
fn random_key() -> Vec<u8> {
    use std::io::Read;
    let mut key = vec![0u8; 1024];
    std::fs::File::open("/dev/urandom").and_then(|mut f| f.read_exact(&mut key)).expect("/dev/urandom");
    key
}

fn run(cmd: &mut Command, what: &str) -> Output {
    let out = cmd.output().unwrap_or_else(|e| panic!("{what}: {e}"));
    assert!(out.status.success(), "{what} failed: {}", String::from_utf8_lossy(&out.stderr));
    out
}

fn wait_for(what: &str, limit: Duration, mut done: impl FnMut() -> bool) {
    let deadline = Instant::now() + limit;
    while !done() {
        assert!(Instant::now() < deadline, "timed out after {limit:?} waiting for {what}");
        std::thread::sleep(Duration::from_millis(250));
    }
}

#[test]
fn sbatch_array_with_a_cancelled_and_requeued_task_gives_the_unsharded_bytes() {
    if let Some(why) = missing_requirement() {
        assert!(std::env::var_os("CI").is_none(), "the Slurm test cannot run under CI: {why}");
        eprintln!("skipping the Slurm test: {why}");
        return;
    }
    let root = Path::new(env!("CARGO_TARGET_TMPDIR")).join("slurm_cluster");
    let started = Instant::now();
    let cluster = Cluster::start(&root.join("cluster"));
    let cluster_s = started.elapsed().as_secs_f64();
    // A private copy: a rebuild of the shared target folder must not swap the program between the runs.
    let bin = root.join("lychee-sim");
    std::fs::copy(env!("CARGO_BIN_EXE_lychee-sim"), &bin).expect("copy the binary");
    let (sharded, unsharded) = (root.join("sharded"), root.join("unsharded"));
    let _ = std::fs::remove_dir_all(&sharded);
    let _ = std::fs::remove_dir_all(&unsharded);
    let sbatch = Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/generate.sbatch");

    let t = Instant::now();
    let out = run(
        cluster
            .slurm("sbatch")
            .args(["--parsable", &format!("--array=0-{}", TASKS - 1), "--cpus-per-task=1", "--mem=0"])
            .arg(&sbatch)
            .env("OUT", &sharded)
            .env("COUNT", COUNT.to_string())
            .env("SEED", SEED)
            .env("LYCHEE_SIM", &bin)
            .env("LYCHEE_SIM_CACHE_DIR", root.join("cache")),
        "sbatch",
    );
    let array = String::from_utf8_lossy(&out.stdout).trim().to_string();
    let victim = format!("{array}_1");

    // Task 1 makes scenes 1 and 4: cancel it once scene 1 is complete, before its shard record exists.
    wait_for("task 1's first scene", TIMEOUT, || sharded.join("scenes/000001/scene.json").exists());
    run(cluster.slurm("scancel").arg(&victim), "scancel");
    wait_for("the cancelled task to leave the queue", Duration::from_secs(60), || {
        !cluster.queue().iter().any(|(id, _)| *id == victim)
    });
    assert!(
        !sharded.join(format!("shards/shard-1-of-{TASKS}.json")).exists(),
        "task 1 finished before it was cancelled; the test did not interrupt it"
    );
    run(cluster.slurm("scontrol").args(["requeue", &victim]), "scontrol requeue");
    // Slurm holds a requeued job back for two minutes; this test has no reason to wait.
    run(cluster.slurm("scontrol").args(["update", &format!("JobId={victim}"), "StartTime=now"]), "scontrol update");
    let deadline = Instant::now() + TIMEOUT;
    while !(sharded.join("manifest.json").exists() && cluster.queue().is_empty()) {
        assert!(Instant::now() < deadline, "the array and its merge did not end in {TIMEOUT:?}\n{}", cluster.logs());
        std::thread::sleep(Duration::from_millis(500));
    }
    let slurm_s = t.elapsed().as_secs_f64();
    let log =
        std::fs::read_to_string(cluster.dir.join(format!("jobs/lychee-generate-{array}_1.log"))).expect("task 1's log");
    assert!(log.contains("(1 made, 1 already complete)"), "the requeued task did not resume:\n{log}");

    let t = Instant::now();
    run(
        Command::new(&bin)
            .args(["generate", "--no-progress", "--count", &COUNT.to_string(), "--seed", SEED, "--out"])
            .arg(&unsharded)
            .env("LYCHEE_SIM_CACHE_DIR", root.join("cache"))
            .env_remove("SLURM_ARRAY_TASK_ID")
            .env_remove("JOB_COMPLETION_INDEX"),
        "unsharded generate",
    );
    let unsharded_s = t.elapsed().as_secs_f64();
    common::assert_same_set(&unsharded, &sharded, "the Slurm array's merged set");
    eprintln!(
        "slurm: cluster up in {cluster_s:.1} s; array of {TASKS} (one cancelled and requeued) and merge in \
         {slurm_s:.1} s; unsharded generate of {COUNT} scenes in {unsharded_s:.1} s"
    );
    drop(cluster);
}
