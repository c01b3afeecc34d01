// rehap-sim's console mode; see realtime.hpp.
//
// One loop, one thread, for every device the process serves (--devices N;
// one is just N = 1). It sleeps until the next moment something can happen
// to any of them: a byte from a host (poll wakes), a device's next comm task
// release (the only place the firmware writes to the serial line, so the
// only time output can appear), a scheduled fault, the end of --duration or
// a stop signal. On waking every machine is advanced to the wall clock — in
// lockstep with the device's own task releases, so its schedule is exact
// whatever the host machine's jitter — and the bytes are pumped between each
// serial line and its pseudo-terminal or TCP client. A host byte thus waits
// in the device's receive buffer for the next comm release, as on the Due.
// With no TCP client nobody can read a device's output, so for it the loop
// only wakes every kUnreadSliceUs to keep the simulated time near the wall.
// The devices start together, so their comm releases share one 2 ms grid
// and the wake-ups do not grow with N. Nothing is shared between devices
// but the loop and the clock: each has its own rig, line, noise and faults.
#include "realtime.hpp"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <pty.h>
#include <signal.h>
#include <sys/socket.h>
#include <termios.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include "sched/task_table.hpp"
#include "sim_rig.hpp"

namespace rehap::sim {

namespace {

volatile sig_atomic_t g_stop = 0;
void on_signal(int) { g_stop = 1; }

void set_nonblocking(int fd) { fcntl(fd, F_SETFL, fcntl(fd, F_GETFL) | O_NONBLOCK); }

// The serial line's far end: a pty master or the current TCP client.
class Port {
 public:
  // `tag` names the device in messages ("" when the process serves one).
  explicit Port(std::string tag) : tag_(std::move(tag)) {}
  virtual ~Port() = default;
  virtual void accept_clients() {}
  // Reads what the host sent (nonblocking). Returns bytes, 0 if none.
  // Only a descriptor ppoll() found ready is read (polled()): no system
  // call per wake-up for a line that has nothing.
  virtual ssize_t read(uint8_t* out, size_t capacity) = 0;
  // Writes what the device sent; bytes that do not fit are dropped, as a
  // USB host that is not reading loses them.
  virtual void write(const uint8_t* data, size_t length) = 0;
  virtual void fds(std::vector<pollfd>& out) const = 0;
  // What ppoll() said of the descriptors fds() gave, in the same order.
  virtual void polled(const pollfd* fds, size_t count) = 0;
  // False when nobody can be reading what the device sends (a TCP port
  // with no client); a pty cannot tell, so it always may be.
  virtual bool has_reader() const { return true; }
  // The line printed on stdout for the host to find it: "pty PATH" or "tcp HOST:PORT".
  virtual std::string announcement() const = 0;

 protected:
  const std::string tag_;
};

class PtyPort final : public Port {
 public:
  explicit PtyPort(std::string tag) : Port(std::move(tag)) {
    char name[256] = {};
    if (openpty(&master_, &slave_, name, nullptr, nullptr) != 0) {
      throw std::runtime_error(std::string("openpty: ") + std::strerror(errno));
    }
    // Raw: no echo, no line discipline; the protocol is binary.
    termios t{};
    tcgetattr(slave_, &t);
    cfmakeraw(&t);
    tcsetattr(slave_, TCSANOW, &t);
    set_nonblocking(master_);
    path_ = name;
    // The slave stays open here too, so a client closing it (a gateway
    // restarting) does not hang up the line: the next open finds the same
    // running device, as a USB cable re-plugged would.
  }
  ~PtyPort() override {
    close(master_);
    close(slave_);
  }
  std::string announcement() const override { return "pty " + path_; }
  ssize_t read(uint8_t* out, size_t capacity) override {
    if (!readable_) return 0;
    const ssize_t n = ::read(master_, out, capacity);
    if (n > 0) return n;
    readable_ = false;
    return 0;
  }
  void write(const uint8_t* data, size_t length) override {
    size_t done = 0;
    while (done < length) {
      const ssize_t n = ::write(master_, data + done, length - done);
      if (n <= 0) return;
      done += static_cast<size_t>(n);
    }
  }
  void fds(std::vector<pollfd>& out) const override { out.push_back({master_, POLLIN, 0}); }
  void polled(const pollfd* fds, size_t) override { readable_ = fds[0].revents != 0; }

 private:
  bool readable_ = false;
  int master_ = -1;
  int slave_ = -1;
  std::string path_;
};

class TcpPort final : public Port {
 public:
  TcpPort(std::string tag, const std::string& host, uint16_t port) : Port(std::move(tag)) {
    listen_ = socket(AF_INET, SOCK_STREAM, 0);
    if (listen_ < 0) throw std::runtime_error(std::string("socket: ") + std::strerror(errno));
    int one = 1;
    setsockopt(listen_, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
    sockaddr_in addr{};
    addr.sin_family = AF_INET;
    addr.sin_port = htons(port);
    if (inet_pton(AF_INET, host.c_str(), &addr.sin_addr) != 1) {
      throw std::runtime_error("--tcp: not an IPv4 address: " + host);
    }
    if (bind(listen_, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0) {
      throw std::runtime_error("bind " + host + ":" + std::to_string(port) + ": " + std::strerror(errno));
    }
    if (::listen(listen_, 4) != 0) throw std::runtime_error(std::string("listen: ") + std::strerror(errno));
    set_nonblocking(listen_);
    socklen_t len = sizeof addr;
    getsockname(listen_, reinterpret_cast<sockaddr*>(&addr), &len);
    char text[64];
    inet_ntop(AF_INET, &addr.sin_addr, text, sizeof text);
    address_ = std::string(text) + ":" + std::to_string(ntohs(addr.sin_port));
  }
  ~TcpPort() override {
    drop_client();
    close(listen_);
  }
  std::string announcement() const override { return "tcp " + address_; }

  void accept_clients() override {
    if (!listen_ready_) return;
    listen_ready_ = false;
    for (;;) {
      const int fd = accept(listen_, nullptr, nullptr);
      if (fd < 0) return;
      if (client_ >= 0) {
        // One host at a time: a second one is turned away.
        std::fprintf(stderr, "rehap-sim: %srefused a second client (one at a time)\n", tag_.c_str());
        close(fd);
        continue;
      }
      client_ = fd;
      set_nonblocking(client_);
      int one = 1;
      setsockopt(client_, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
      std::fprintf(stderr, "rehap-sim: %sclient connected\n", tag_.c_str());
    }
  }
  ssize_t read(uint8_t* out, size_t capacity) override {
    if (client_ < 0 || !client_ready_) return 0;
    const ssize_t n = recv(client_, out, capacity, 0);
    if (n > 0) return n;
    client_ready_ = false;
    if (n == 0 || (errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR)) {
      std::fprintf(stderr, "rehap-sim: %sclient disconnected (the device keeps running)\n", tag_.c_str());
      drop_client();
    }
    return 0;
  }
  void write(const uint8_t* data, size_t length) override {
    if (client_ < 0) return;  // nobody listening: the bytes are lost
    size_t done = 0;
    while (done < length) {
      const ssize_t n = send(client_, data + done, length - done, MSG_NOSIGNAL);
      if (n <= 0) return;
      done += static_cast<size_t>(n);
    }
  }
  void fds(std::vector<pollfd>& out) const override {
    out.push_back({listen_, POLLIN, 0});
    if (client_ >= 0) out.push_back({client_, POLLIN, 0});
  }
  void polled(const pollfd* fds, size_t count) override {
    listen_ready_ = fds[0].revents != 0;
    client_ready_ = client_ >= 0 && count > 1 && fds[1].revents != 0;
  }
  bool has_reader() const override { return client_ >= 0; }

 private:
  void drop_client() {
    if (client_ >= 0) close(client_);
    client_ = -1;
  }
  int listen_ = -1;
  int client_ = -1;
  bool listen_ready_ = false;
  bool client_ready_ = false;
  std::string address_;
};

// What the device sent, out to the host.
void pump_output(SimRig& rig, Port& port) {
  uint8_t buffer[4096];
  for (;;) {
    const size_t n = rig.host_link().read(buffer, sizeof buffer);
    if (n == 0) break;
    port.write(buffer, n);
  }
}

// A new client, the host's bytes into the device's receive buffer, and the
// device's output.
void pump(SimRig& rig, Port& port) {
  uint8_t buffer[4096];
  port.accept_clients();
  for (;;) {
    const ssize_t n = port.read(buffer, sizeof buffer);
    if (n <= 0) break;
    rig.host_link().write(buffer, static_cast<size_t>(n));
  }
  pump_output(rig, port);
}

constexpr uint64_t kNever = std::numeric_limits<uint64_t>::max();
// A host machine that stalled this long is not replayed faster than the
// device could run: the simulated time just falls behind the wall.
constexpr uint64_t kStallCapUs = 200000;
// With nobody reading, how far the simulated time may lag the wall between
// wake-ups (well under the stall cap, so it never falls behind for good).
constexpr uint64_t kUnreadSliceUs = 100000;

// Simulated time against the wall clock: sim = base_sim + speed * (wall - base).
class WallMap {
 public:
  using clock = std::chrono::steady_clock;
  explicit WallMap(double speed) : speed_(speed), base_(clock::now()) {}

  // The simulated time the wall clock has reached; after a stall longer
  // than the cap, no more than `now_us` + cap, and the map starts afresh there.
  uint64_t target_us(uint64_t now_us) {
    const clock::time_point wall = clock::now();
    const double elapsed_ns = static_cast<double>(std::chrono::nanoseconds(wall - base_).count());
    const uint64_t target = base_sim_us_ + static_cast<uint64_t>(elapsed_ns * speed_ * 1e-3);
    if (target <= now_us + kStallCapUs) return target;
    base_ = wall;
    base_sim_us_ = now_us + kStallCapUs;
    return base_sim_us_;
  }

  // Nanoseconds of wall time until the simulated time reaches `sim_us`
  // (rounded up, and a microsecond more so that target_us() has reached it
  // on waking), 0 if it already has.
  int64_t wall_ns_until(uint64_t sim_us) const {
    if (sim_us <= base_sim_us_) return 0;
    const double due_ns = static_cast<double>(sim_us - base_sim_us_) * 1e3 / speed_ + 1e3;
    const double left_ns = due_ns - static_cast<double>(std::chrono::nanoseconds(clock::now() - base_).count());
    return left_ns > 0.0 ? static_cast<int64_t>(std::ceil(left_ns)) : 0;
  }

 private:
  double speed_;
  clock::time_point base_;
  uint64_t base_sim_us_ = 0;
};

// The first release of the device's comm task after `now_us`: the table
// releases it on a fixed grid from its start (sched/task_table.hpp), and
// only that task writes to the serial line (device/core/device).
uint64_t next_comm_release_us(const SimRig& rig, uint64_t start_us, uint64_t now_us) {
  const sched::TaskTable& tasks = rig.device().tasks();
  const uint64_t period = tasks.config(static_cast<uint8_t>(sched::Task::kComm)).period_us;
  return start_us + ((now_us - start_us) / period + 1) * period;
}

// The first injection or removal scheduled after `now_us`.
uint64_t next_fault_us(const FaultSchedule& schedule, uint64_t now_us) {
  uint64_t next = kNever;
  for (const FaultInjection& f : schedule.faults()) {
    for (const double t_s : {f.at_s, f.until_s}) {
      if (t_s < 0.0) continue;
      const uint64_t t_us = static_cast<uint64_t>(std::ceil(t_s * 1e6));
      if (t_us > now_us) next = std::min(next, t_us);
    }
  }
  return next;
}

// One device the loop serves: its machine, the far end of its line, its
// faults. Nothing here is shared with another device.
struct RealtimeDevice {
  RealtimeDevice(const PlantParams& params, uint32_t boot, uint64_t seed, std::vector<FaultInjection> faults,
                 std::string name)
      : rig(params, boot, seed), schedule(std::move(faults)), boot_id(boot), tag(std::move(name)) {}
  SimRig rig;
  FaultSchedule schedule;
  std::unique_ptr<Port> port;
  size_t announced = 0;  // injections already said on stderr
  uint32_t boot_id;
  std::string tag;  // "device K: " in messages, "" when the process serves one
};

// Device `index`'s line.
std::unique_ptr<Port> open_port(const RealtimeOptions& options, size_t index, const std::string& tag) {
  if (options.pty) return std::make_unique<PtyPort>(tag);
  uint16_t port = 0;
  if (options.tcp_port != 0) {
    const size_t wanted = options.tcp_port + index;
    if (wanted > 65535) {
      throw std::runtime_error("--tcp " + std::to_string(options.tcp_port) + " with --devices " +
                               std::to_string(options.devices) + ": device " + std::to_string(index + 1) +
                               " would need port " + std::to_string(wanted) + " (past 65535)");
    }
    port = static_cast<uint16_t>(wanted);
  }
  return std::make_unique<TcpPort>(tag, options.tcp_host, port);
}

// Up to `target_us`, stopping at every comm release (its output goes out at
// once, as the Due's USB drains continuously, even when catching up) and at
// every scheduled fault (applied at its exact time).
void advance(RealtimeDevice& d, uint64_t start_us, uint64_t target_us) {
  while (d.rig.now_us() < target_us) {
    const uint64_t now = d.rig.now_us();
    d.rig.run_until_us(std::min({target_us, next_comm_release_us(d.rig, start_us, now), next_fault_us(d.schedule, now)}));
    d.schedule.step(d.rig, d.rig.now_s());
    pump_output(d.rig, *d.port);
  }
  for (; d.announced < d.schedule.log().size(); ++d.announced) {
    std::fprintf(stderr, "rehap-sim: %sinjected %s\n", d.tag.c_str(), d.schedule.log()[d.announced].dump().c_str());
  }
}

// When the loop must next wake for this device: its next comm release if
// someone may read its output (else a slice later), or its next fault.
uint64_t next_wake_us(const RealtimeDevice& d, uint64_t start_us, uint64_t now_us) {
  const uint64_t output_us = d.port->has_reader() ? next_comm_release_us(d.rig, start_us, now_us) : now_us + kUnreadSliceUs;
  return std::min(output_us, next_fault_us(d.schedule, now_us));
}

// Installs the stop handler and blocks SIGINT/SIGTERM; returns the mask that
// unblocks them, for ppoll(). The stop signals are taken only inside
// ppoll(), which unblocks them atomically: one arriving while the machines
// run is never lost to a sleep that began after the g_stop check.
sigset_t block_stop_signals() {
  struct sigaction sa {};
  sa.sa_handler = on_signal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
  signal(SIGPIPE, SIG_IGN);
  sigset_t stop_signals;
  sigset_t unblocked;
  sigemptyset(&stop_signals);
  sigaddset(&stop_signals, SIGINT);
  sigaddset(&stop_signals, SIGTERM);
  sigprocmask(SIG_BLOCK, &stop_signals, &unblocked);
  sigdelset(&unblocked, SIGINT);
  sigdelset(&unblocked, SIGTERM);
  return unblocked;
}

}  // namespace

int run_realtime(const PlantParams& params, const RealtimeOptions& options) {
  if (options.devices == 0) throw std::runtime_error("--devices must be at least 1");
  const sigset_t unblocked = block_stop_signals();

  std::vector<std::unique_ptr<RealtimeDevice>> devices;
  for (size_t i = 0; i < options.devices; ++i) {
    const std::string tag = options.devices > 1 ? "device " + std::to_string(i + 1) + ": " : "";
    auto d = std::make_unique<RealtimeDevice>(params, options.boot_id + static_cast<uint32_t>(i), options.seed + i,
                                              options.faults, tag);
    if (options.noise_rate > 0.0) {
      const NoisyLink::Rates r{options.noise_rate * (1.0 - options.noise_drop_fraction),
                               options.noise_rate * options.noise_drop_fraction};
      d->rig.noise().set_rx(r);
      d->rig.noise().set_tx(r);
    }
    d->port = open_port(options, i, tag);
    devices.push_back(std::move(d));
  }
  // Every device's line, in order, once all are open (none if one fails),
  // before anything else is said.
  for (const auto& d : devices) std::printf("%s\n", d->port->announcement().c_str());
  std::fflush(stdout);
  for (const auto& d : devices) {
    std::fprintf(stderr, "rehap-sim: %sboot id 0x%08x, patient %.2f m / %.1f kg, real time x%g\n", d->tag.c_str(),
                 d->boot_id, params.patient_height_m, params.patient_weight_kg, options.speed);
  }

  // Started together: every device's tasks run on the same grid of
  // simulated time, which the loop keeps common to all of them.
  for (auto& d : devices) d->rig.start();
  const uint64_t start_us = devices.front()->rig.now_us();
  const auto now_us = [&] { return devices.front()->rig.now_us(); };
  const uint64_t end_us =
      options.duration_s > 0.0 ? static_cast<uint64_t>(std::ceil(options.duration_s * 1e6)) : kNever;
  WallMap wall(options.speed);
  std::vector<pollfd> fds;
  std::vector<size_t> first_fd(devices.size() + 1);  // device i's descriptors: [first_fd[i], first_fd[i + 1])
  const auto advance_to_wall = [&] {
    const uint64_t target = wall.target_us(now_us());
    for (auto& d : devices) advance(*d, start_us, target);
  };
  while (!g_stop) {
    advance_to_wall();
    for (auto& d : devices) pump(d->rig, *d->port);  // the hosts' bytes arrive now: read by the next comm release
    const uint64_t now = now_us();
    if (now >= end_us) break;
    uint64_t wake_us = end_us;
    for (const auto& d : devices) wake_us = std::min(wake_us, next_wake_us(*d, start_us, now));
    const int64_t wait_ns = wall.wall_ns_until(wake_us);
    const timespec wait{static_cast<time_t>(wait_ns / 1000000000), static_cast<long>(wait_ns % 1000000000)};
    fds.clear();
    for (size_t i = 0; i < devices.size(); ++i) {
      first_fd[i] = fds.size();
      devices[i]->port->fds(fds);
    }
    first_fd[devices.size()] = fds.size();
    ppoll(fds.data(), fds.size(), &wait, &unblocked);
    for (size_t i = 0; i < devices.size(); ++i) {
      devices[i]->port->polled(fds.data() + first_fd[i], first_fd[i + 1] - first_fd[i]);
    }
  }
  if (g_stop) advance_to_wall();  // the stop comes now, not when the loop last woke
  for (auto& d : devices) d->rig.shut_down();  // local e-stop: motors off, the host hears a fault event
  for (auto& d : devices) {
    d->rig.run_until_us(d->rig.now_us() + 5000u);
    pump(d->rig, *d->port);
    std::fprintf(stderr, "rehap-sim: %sstopped at %.3f s, motors off\n", d->tag.c_str(), d->rig.now_s());
  }
  return 0;
}

}  // namespace rehap::sim
