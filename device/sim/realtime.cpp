// rehap-sim's console mode; see realtime.hpp.
//
// One loop, one thread: every millisecond of wall time (or sooner, when a
// byte arrives) the machine is advanced to the wall clock — in lockstep with
// the device's own task releases, so its schedule is exact whatever the
// host machine's jitter — and the bytes are pumped between the serial line
// and the pseudo-terminal or the TCP client.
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

#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

#include "sim_rig.hpp"

namespace rehap::sim {

namespace {

volatile sig_atomic_t g_stop = 0;
void on_signal(int) { g_stop = 1; }

void set_nonblocking(int fd) { fcntl(fd, F_SETFL, fcntl(fd, F_GETFL) | O_NONBLOCK); }

// The serial line's far end: a pty master or the current TCP client.
class Port {
 public:
  virtual ~Port() = default;
  virtual void accept_clients() {}
  // Reads what the host sent (nonblocking). Returns bytes, 0 if none.
  virtual ssize_t read(uint8_t* out, size_t capacity) = 0;
  // Writes what the device sent; bytes that do not fit are dropped, as a
  // USB host that is not reading loses them.
  virtual void write(const uint8_t* data, size_t length) = 0;
  virtual void fds(std::vector<pollfd>& out) const = 0;
};

class PtyPort final : public Port {
 public:
  PtyPort() {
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
  const std::string& path() const { return path_; }
  ssize_t read(uint8_t* out, size_t capacity) override {
    const ssize_t n = ::read(master_, out, capacity);
    return n > 0 ? n : 0;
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

 private:
  int master_ = -1;
  int slave_ = -1;
  std::string path_;
};

class TcpPort final : public Port {
 public:
  TcpPort(const std::string& host, uint16_t port) {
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
  const std::string& address() const { return address_; }

  void accept_clients() override {
    for (;;) {
      const int fd = accept(listen_, nullptr, nullptr);
      if (fd < 0) return;
      if (client_ >= 0) {
        // One host at a time: a second one is turned away.
        std::fprintf(stderr, "rehap-sim: refused a second client (one at a time)\n");
        close(fd);
        continue;
      }
      client_ = fd;
      set_nonblocking(client_);
      int one = 1;
      setsockopt(client_, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
      std::fprintf(stderr, "rehap-sim: client connected\n");
    }
  }
  ssize_t read(uint8_t* out, size_t capacity) override {
    if (client_ < 0) return 0;
    const ssize_t n = recv(client_, out, capacity, 0);
    if (n > 0) return n;
    if (n == 0 || (errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR)) {
      std::fprintf(stderr, "rehap-sim: client disconnected (the device keeps running)\n");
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

 private:
  void drop_client() {
    if (client_ >= 0) close(client_);
    client_ = -1;
  }
  int listen_ = -1;
  int client_ = -1;
  std::string address_;
};

void pump(SimRig& rig, Port& port) {
  uint8_t buffer[4096];
  port.accept_clients();
  for (;;) {
    const ssize_t n = port.read(buffer, sizeof buffer);
    if (n <= 0) break;
    rig.host_link().write(buffer, static_cast<size_t>(n));
  }
  for (;;) {
    const size_t n = rig.host_link().read(buffer, sizeof buffer);
    if (n == 0) break;
    port.write(buffer, n);
  }
}

}  // namespace

int run_realtime(const PlantParams& params, const RealtimeOptions& options) {
  struct sigaction sa {};
  sa.sa_handler = on_signal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
  signal(SIGPIPE, SIG_IGN);

  SimRig rig(params, options.boot_id, options.seed);
  if (options.noise_rate > 0.0) {
    const NoisyLink::Rates r{options.noise_rate * (1.0 - options.noise_drop_fraction),
                             options.noise_rate * options.noise_drop_fraction};
    rig.noise().set_rx(r);
    rig.noise().set_tx(r);
  }

  std::unique_ptr<Port> port;
  if (options.pty) {
    auto p = std::make_unique<PtyPort>();
    std::printf("pty %s\n", p->path().c_str());
    port = std::move(p);
  } else {
    auto p = std::make_unique<TcpPort>(options.tcp_host, options.tcp_port);
    std::printf("tcp %s\n", p->address().c_str());
    port = std::move(p);
  }
  std::fflush(stdout);
  std::fprintf(stderr, "rehap-sim: boot id 0x%08x, patient %.2f m / %.1f kg, real time x%g\n", options.boot_id,
               params.patient_height_m, params.patient_weight_kg, options.speed);

  rig.start();
  FaultSchedule schedule(options.faults);
  size_t announced = 0;
  using clock = std::chrono::steady_clock;
  clock::time_point base = clock::now();
  uint64_t base_sim_us = 0;
  std::vector<pollfd> fds;
  while (!g_stop) {
    const double wall_s = std::chrono::duration<double>(clock::now() - base).count();
    uint64_t target = base_sim_us + static_cast<uint64_t>(wall_s * options.speed * 1e6);
    // A host machine that stalled for long: do not try to replay it faster
    // than the device could; the simulated time just falls behind the wall.
    if (target > rig.now_us() + 200000u) {
      target = rig.now_us() + 200000u;
      base = clock::now();
      base_sim_us = target;
    }
    // Advance in 1 ms slices, pumping bytes between them (the device's comm
    // task reads every 2 ms; inside a slice it steps release by release).
    while (rig.now_us() < target && !g_stop) {
      rig.run_until_us(std::min<uint64_t>(target, rig.now_us() + 1000u));
      schedule.step(rig, rig.now_s());
      pump(rig, *port);
    }
    for (; announced < schedule.log().size(); ++announced) {
      std::fprintf(stderr, "rehap-sim: injected %s\n", schedule.log()[announced].dump().c_str());
    }
    pump(rig, *port);
    if (options.duration_s > 0.0 && rig.now_s() >= options.duration_s) break;
    fds.clear();
    port->fds(fds);
    timespec wait{0, 500000};  // 0.5 ms, or sooner on input
    ppoll(fds.data(), fds.size(), &wait, nullptr);
  }
  rig.shut_down();  // local e-stop: motors off, the host hears a fault event
  rig.run_until_us(rig.now_us() + 5000u);
  pump(rig, *port);
  std::fprintf(stderr, "rehap-sim: stopped at %.3f s, motors off\n", rig.now_s());
  return 0;
}

}  // namespace rehap::sim
