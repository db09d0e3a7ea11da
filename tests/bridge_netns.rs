//! Issue 11: the bridge across a real network hop. The test makes two network namespaces
//! joined by a veth pair (10.231.<n>.1 and .2, addresses of these test hosts only), runs an
//! `rsm-hil io-endpoint` in the first and the whole process set (`rsm-hil run --plant bridge
//! --endpoint 10.231.<n>.1:PORT`, lockstep) in the second, and checks that the run over the
//! veth pair computes the same bits as the emulator run on one host: every actuation and
//! every true state of the 1000 cycles, with nothing lost or rejected on the wire. Where
//! namespaces cannot be made (no root, no `ip`), it says so and skips.

mod hil_support;

use std::process::{Command, Stdio};

use rsm_ipc::{Actuation, PlantTruth};
use rsm_recordings::{RecordedSample, read_recording};

/// Runs `ip` with `args`; `Err` with its message if it fails.
fn ip(args: &[&str]) -> Result<(), String> {
    let output = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| format!("ip: {e}"))?;
    if output.status.success() {
        Ok(())
    } else {
        Err(format!(
            "ip {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&output.stderr).trim()
        ))
    }
}

/// Two namespaces joined by a veth pair; removed on drop.
struct Hosts {
    a: String,
    b: String,
    address_a: String,
}

impl Hosts {
    fn make() -> Result<Self, String> {
        let id = std::process::id();
        let a = format!("rsmhil-a-{id}");
        let b = format!("rsmhil-b-{id}");
        // veth names: at most 15 bytes.
        let (va, vb) = (
            format!("rva{}", id % 100_000),
            format!("rvb{}", id % 100_000),
        );
        let net = id % 250 + 1;
        let address_a = format!("10.231.{net}.1");
        let address_b = format!("10.231.{net}.2");
        ip(&["netns", "add", &a])?;
        let hosts = Hosts {
            a: a.clone(),
            b: b.clone(),
            address_a: address_a.clone(),
        };
        ip(&["netns", "add", &b])?;
        ip(&["link", "add", &va, "type", "veth", "peer", "name", &vb])?;
        ip(&["link", "set", &va, "netns", &a])?;
        ip(&["link", "set", &vb, "netns", &b])?;
        ip(&[
            "-n",
            &a,
            "addr",
            "add",
            &format!("{address_a}/30"),
            "dev",
            &va,
        ])?;
        ip(&[
            "-n",
            &b,
            "addr",
            "add",
            &format!("{address_b}/30"),
            "dev",
            &vb,
        ])?;
        for (ns, dev) in [(&a, &va), (&b, &vb)] {
            ip(&["-n", ns, "link", "set", dev, "up"])?;
            ip(&["-n", ns, "link", "set", "lo", "up"])?;
        }
        Ok(hosts)
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        // Deleting a namespace deletes its end of the veth pair, and with it the pair.
        let _ = ip(&["netns", "del", &self.a]);
        let _ = ip(&["netns", "del", &self.b]);
    }
}

fn bits<T: RecordedSample, const N: usize>(
    path: &std::path::Path,
    f: impl Fn(&T) -> [u64; N],
) -> Vec<[u64; N]> {
    let recording = read_recording(path).expect("recording");
    assert!(recording.integrity.complete, "{:?}", recording.integrity);
    recording.samples::<T>().map(|s| f(&s)).collect()
}

#[test]
fn a_lockstep_run_across_a_veth_pair_is_bit_identical_to_the_emulator_run() {
    let hosts = match Hosts::make() {
        Ok(hosts) => hosts,
        Err(reason) => {
            println!("SKIPPED: cannot make network namespaces here ({reason})");
            return;
        }
    };
    let dir = hil_support::scratch_dir("netns");
    let exe = env!("CARGO_BIN_EXE_rsm-hil");
    let config = hil_support::default_config();
    let endpoint_address = format!("{}:47000", hosts.address_a);
    let mut endpoint = Command::new("ip")
        .args(["netns", "exec", &hosts.a, exe, "io-endpoint", "--config"])
        .arg(&config)
        .args(["--run-id", "netns-endpoint", "--listen", &endpoint_address])
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("io-endpoint in namespace a");
    let over_veth = dir.join("veth.mcap");
    let output = Command::new("ip")
        .args(["netns", "exec", &hosts.b, exe, "run", "--config"])
        .arg(&config)
        .args([
            "--mode",
            "lockstep",
            "--plant",
            "bridge",
            "--endpoint",
            &endpoint_address,
            "--duration",
            "0.25",
            "--record",
            over_veth.to_str().expect("utf-8 path"),
            "--json",
        ])
        .output()
        .expect("rsm-hil run in namespace b");
    let _ = endpoint.kill();
    let _ = endpoint.wait();
    assert!(
        output.status.success(),
        "the run across the veth pair: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let summary = hil_support::summary(&output);
    assert_eq!(summary["cycles"].as_u64(), Some(1000), "{summary}");
    let wire = &summary["wire"];
    assert_eq!(
        wire["endpoint"].as_str(),
        Some(endpoint_address.as_str()),
        "{wire}"
    );
    for key in [
        "frames_lost",
        "frames_duplicated",
        "frames_reordered",
        "frames_bad_crc",
        "frames_malformed",
        "frames_wrong_session",
        "acts_missing",
    ] {
        assert_eq!(wire[key].as_u64(), Some(0), "{key}: {wire}");
    }

    let local = dir.join("emulator.mcap");
    let output = hil_support::run(&[
        "--mode",
        "lockstep",
        "--duration",
        "0.25",
        "--record",
        local.to_str().expect("utf-8 path"),
        "--json",
    ]);
    assert!(output.status.success());
    let a = bits::<Actuation, 8>(&over_veth, Actuation::value_bits);
    let b = bits::<Actuation, 8>(&local, Actuation::value_bits);
    assert_eq!(a.len(), 1000);
    assert!(
        a == b,
        "the actuations across the veth pair differ from the emulator run's"
    );
    let a = bits::<PlantTruth, 13>(&over_veth, PlantTruth::value_bits);
    let b = bits::<PlantTruth, 13>(&local, PlantTruth::value_bits);
    assert_eq!(a.len(), 1000);
    assert!(
        a == b,
        "the truth across the veth pair differs from the emulator run's"
    );
    println!("1000 lockstep cycles across a veth pair: bit-identical to the emulator run");
}
