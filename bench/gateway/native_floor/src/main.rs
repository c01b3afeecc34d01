// What the gateway's per-report path costs with no interpreter on it: a peer
// process writes 95 bytes every 10 ms over loopback TCP (a state report's
// size and rate); this process receives them on a thread blocked in read and
// puts each one on Zenoh (express, congestion drop, as the gateway's state
// publisher) to a subscriber in a third process. Prints this process's CPU
// per message (all its threads, schedstat), and per thread with its
// voluntary wake-ups. Loopback only, multicast scouting and gossip off.
//
//     cargo run --release -- [SECONDS]      (bench/gateway/README.md)
use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use zenoh::Wait;
use zenoh::qos::CongestionControl;

fn cpu_ns() -> u64 {
    let mut total = 0;
    for task in std::fs::read_dir("/proc/self/task").unwrap() {
        let path = task.unwrap().path().join("schedstat");
        if let Ok(text) = std::fs::read_to_string(path) {
            total += text.split_whitespace().next().unwrap().parse::<u64>().unwrap();
        }
    }
    total
}

fn threads() -> std::collections::BTreeMap<String, (String, u64, u64)> {
    let mut out = std::collections::BTreeMap::new();
    for task in std::fs::read_dir("/proc/self/task").unwrap() {
        let dir = task.unwrap().path();
        let tid = dir.file_name().unwrap().to_string_lossy().to_string();
        let comm = std::fs::read_to_string(dir.join("comm")).unwrap_or_default().trim().to_string();
        let ns = std::fs::read_to_string(dir.join("schedstat")).ok()
            .and_then(|t| t.split_whitespace().next().map(|v| v.parse::<u64>().unwrap())).unwrap_or(0);
        let vol = std::fs::read_to_string(dir.join("status")).ok().and_then(|t| {
            t.lines().find(|l| l.starts_with("voluntary_ctxt_switches:"))
                .map(|l| l.split_whitespace().nth(1).unwrap().parse::<u64>().unwrap())
        }).unwrap_or(0);
        out.insert(tid, (comm, ns, vol));
    }
    out
}

fn config(listen: Option<u16>, connect: Option<u16>) -> zenoh::Config {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", r#""peer""#).unwrap();
    c.insert_json5("scouting/multicast/enabled", "false").unwrap();
    c.insert_json5("scouting/gossip/enabled", "false").unwrap();
    c.insert_json5("listen/endpoints", &match listen {
        Some(p) => format!(r#"["tcp/127.0.0.1:{p}"]"#),
        None => "[]".into(),
    }).unwrap();
    c.insert_json5("connect/endpoints", &match connect {
        Some(p) => format!(r#"["tcp/127.0.0.1:{p}"]"#),
        None => "[]".into(),
    }).unwrap();
    c
}

fn peer(port: u16) {
    let mut stream = TcpStream::connect(("127.0.0.1", port)).unwrap();
    stream.set_nodelay(true).unwrap();
    let message = [0x55u8; 95];
    let start = Instant::now();
    for i in 1u64.. {
        if stream.write_all(&message).is_err() { return; }
        let next = start + Duration::from_millis(10 * i);
        if let Some(wait) = next.checked_duration_since(Instant::now()) { std::thread::sleep(wait); }
    }
}

fn sub(zport: u16, seconds: u64) {
    let session = zenoh::open(config(None, Some(zport))).wait().unwrap();
    let subscriber = session.declare_subscriber("rehap/bench/state").wait().unwrap();
    let end = Instant::now() + Duration::from_secs(seconds);
    let mut n = 0u64;
    while Instant::now() < end {
        if let Ok(Some(_)) = subscriber.recv_timeout(Duration::from_millis(100)) { n += 1; }
    }
    println!("subscriber received {n}");
    session.close().wait().unwrap();
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    match args.get(1).map(String::as_str) {
        Some("peer") => return peer(args[2].parse().unwrap()),
        Some("sub") => return sub(args[2].parse().unwrap(), args[3].parse().unwrap()),
        _ => {}
    }
    let seconds: u64 = args.get(1).map(|s| s.parse().unwrap()).unwrap_or(20);
    let zport = {
        // a free loopback port for the publishing session to listen on
        let probe = TcpListener::bind("127.0.0.1:0").unwrap();
        probe.local_addr().unwrap().port()
    };
    let session = zenoh::open(config(Some(zport), None)).wait().unwrap();
    let publisher = session.declare_publisher("rehap/bench/state")
        .congestion_control(CongestionControl::Drop).express(true).wait().unwrap();
    let exe = std::env::current_exe().unwrap();
    let mut subscriber = Command::new(&exe).args(["sub", &zport.to_string(), &(seconds + 8).to_string()])
        .stdout(Stdio::inherit()).spawn().unwrap();
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    let mut writer = Command::new(&exe).args(["peer", &port.to_string()]).spawn().unwrap();
    let (mut stream, _) = listener.accept().unwrap();
    std::thread::sleep(Duration::from_secs(1));
    let mut buf = [0u8; 95];
    let mut got = 0u64;
    let warm = Instant::now() + Duration::from_secs(3);
    let (mut t0, mut c0, mut n0) = (None, 0u64, 0u64);
    let mut before = threads();
    loop {
        if stream.read_exact(&mut buf).is_err() { break; }
        publisher.put(&buf[..]).wait().unwrap();
        got += 1;
        if t0.is_none() && Instant::now() >= warm { t0 = Some(Instant::now()); c0 = cpu_ns(); n0 = got; before = threads(); }
        if let Some(t) = t0 { if t.elapsed() >= Duration::from_secs(seconds) { break; } }
    }
    let (cpu, n, wall) = (cpu_ns() - c0, got - n0, t0.unwrap().elapsed().as_secs_f64());
    println!("{n} messages in {wall:.1} s ({:.1} Hz): {:.1} us CPU per message, {:.2} % of a core",
             n as f64 / wall, cpu as f64 / n as f64 / 1e3, cpu as f64 / 1e9 / wall * 100.0);
    for (tid, (comm, ns, vol)) in threads() {
        let (b_ns, b_vol) = before.get(&tid).map(|(_, a, b)| (*a, *b)).unwrap_or((0, 0));
        let per = (ns - b_ns) as f64 / n as f64 / 1e3;
        if per > 0.5 { println!("  {comm:<16} {per:7.1} us/msg  {:.2} wake-ups/msg", (vol - b_vol) as f64 / n as f64); }
    }
    writer.kill().ok();
    writer.wait().ok();
    subscriber.wait().ok();
    session.close().wait().unwrap();
}
