//! After `kill -9` of a process that holds a node, publishers, subscribers and event ports,
//! another process sees it dead, removes its stale resources, and can recreate every port
//! (up to the service limits the dead process had used up).
//!
//! The test binary re-executes itself (`--child <run_id>`) as the process to kill; without
//! that argument it is the parent and runs the test.

use std::error::Error;
use std::io::{BufRead, BufReader};
use std::process::{Command, ExitCode, Stdio};

use rsm_ipc::names::EventDirection;
use rsm_ipc::services::{MAX_PUBLISHERS, SubscriberRole};
use rsm_ipc::{
    Actuation, ControllerState, CycleTiming, IpcNode, Measurement, PlantTruth, RunId, ServiceNames,
    Setpoint,
};

type Result<T> = std::result::Result<T, Box<dyn Error>>;

const READY: &str = "ready";

/// The process to kill: every port of a run, and as many measurement publishers as the
/// service allows, so a stale publisher would block the next one.
fn child(run_id: &str) -> Result<()> {
    let node = IpcNode::new("doomed", ServiceNames::new(RunId::new(run_id)?))?;
    let measurement_publishers = (0..MAX_PUBLISHERS)
        .map(|_| node.publisher::<Measurement>())
        .collect::<std::result::Result<Vec<_>, _>>()?;
    let _ports = (
        measurement_publishers,
        node.publisher::<Actuation>()?,
        node.publisher::<Setpoint>()?,
        node.publisher::<ControllerState>()?,
        node.publisher::<PlantTruth>()?,
        node.publisher::<CycleTiming>()?,
        node.subscriber::<Actuation>(SubscriberRole::RealTime)?,
        node.subscriber::<Measurement>(SubscriberRole::Recorder)?,
        node.notifier(EventDirection::PlantToController)?,
        node.listener(EventDirection::ControllerToPlant)?,
    );
    println!("{READY}");
    loop {
        std::thread::sleep(std::time::Duration::from_secs(1));
    }
}

fn parent() -> Result<()> {
    let run_id = RunId::unique();
    let mut child = Command::new(std::env::current_exe()?)
        .args(["--child", run_id.as_str()])
        .stdout(Stdio::piped())
        .spawn()?;
    let pid = i32::try_from(child.id())?;
    let stdout = child.stdout.take().ok_or("child has no stdout")?;
    let mut line = String::new();
    BufReader::new(stdout).read_line(&mut line)?;
    if line.trim() != READY {
        child.kill()?;
        return Err(format!("child did not get ready, said {line:?}").into());
    }

    // While the child lives, its publishers fill the measurement service.
    let names = ServiceNames::new(run_id);
    let observer = IpcNode::new("observer", names.clone())?;
    {
        let subscriber = observer.subscriber::<Measurement>(SubscriberRole::RealTime)?;
        if subscriber.publisher_count() != MAX_PUBLISHERS {
            return Err("the child's publishers are not visible".into());
        }
        if observer.publisher::<Measurement>().is_ok() {
            return Err("the service should be full while the child lives".into());
        }
    }

    child.kill()?; // SIGKILL
    child.wait()?;

    // The observer, alive throughout, sees the child dead and removes its resources.
    let dead = observer.dead_node_pids()?;
    if !dead.contains(&pid) {
        return Err(format!("the killed child (pid {pid}) is not listed as dead: {dead:?}").into());
    }
    let report = observer.cleanup_dead_nodes();
    if report.cleaned == 0 {
        return Err(format!("cleanup removed nothing: {report:?}").into());
    }
    drop(observer);

    // A node created afterwards finds nothing left of the child.
    let node = IpcNode::new("successor", names)?;
    let dead = node.dead_node_pids()?;
    if dead.contains(&pid) {
        return Err(
            format!("the killed child (pid {pid}) is still listed as dead: {dead:?}").into(),
        );
    }
    // Every port of the dead child can be recreated, the measurement service to its limit.
    let subscriber = node.subscriber::<Measurement>(SubscriberRole::Recorder)?;
    if subscriber.publisher_count() != 0 {
        return Err("the dead child's publishers are still connected".into());
    }
    let _ports = (
        (0..MAX_PUBLISHERS)
            .map(|_| node.publisher::<Measurement>())
            .collect::<std::result::Result<Vec<_>, _>>()?,
        node.publisher::<Actuation>()?,
        node.publisher::<Setpoint>()?,
        node.publisher::<ControllerState>()?,
        node.publisher::<PlantTruth>()?,
        node.publisher::<CycleTiming>()?,
        node.subscriber::<Actuation>(SubscriberRole::RealTime)?,
        node.notifier(EventDirection::PlantToController)?,
        node.listener(EventDirection::ControllerToPlant)?,
    );
    Ok(())
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
    if let Some(i) = args.iter().position(|a| a == "--child") {
        let Some(run_id) = args.get(i + 1) else {
            eprintln!("--child needs a run id");
            return ExitCode::FAILURE;
        };
        return match child(run_id) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("child failed: {e}");
                ExitCode::FAILURE
            }
        };
    }
    match parent() {
        Ok(()) => {
            println!("test stale_resources_of_a_killed_process_are_cleaned ... ok");
            println!("stale_cleanup: 1 passed, 0 failed");
            ExitCode::SUCCESS
        }
        Err(e) => {
            println!("test stale_resources_of_a_killed_process_are_cleaned ... FAILED: {e}");
            println!("stale_cleanup: 0 passed, 1 failed");
            ExitCode::FAILURE
        }
    }
}
