// The application tick under qemu: App<float, FakeBoard> (core/app.hpp, what the DUE sketch
// runs) started by a START frame (trajectory, 2 s, telemetry every tick) and ticked kTicks
// times on an encoder count that follows the trajectory with ±1 count of jitter. Each tick()
// and each poll() is timed (CMSDK timer 0, see platform.hpp); the duty written to the bridge
// is printed as the hex bits of a double so the host build can be compared.
//
// Lines: "app <scalar>", then "a <i> <duty> <tick ticks> <poll ticks>" per tick, then
// "A <running after START> <bytes sent> <ticks>", "calib <ticks> <instructions>", "end".
#include <cstddef>
#include <cstdint>
#include <cstring>

#include "../core/app.hpp"
#include "platform.hpp"
#include "print.hpp"

namespace {

constexpr int kTicks = 400;

struct FakeBoard {
    std::int32_t count = 0;
    float duty = 0.0f;
    std::uint8_t rx[64] = {};
    std::size_t rx_len = 0;
    std::uint32_t sent = 0;
    std::uint8_t flash[512];

    std::int32_t encoder_count() { return count; }
    void pwm_write(float d) { duty = d; }
    std::uint32_t micros() { return timing::timer_now() / 25; }  // 25 MHz timer
    std::size_t serial_read(std::uint8_t* buf, std::size_t cap) {
        const std::size_t n = rx_len < cap ? rx_len : cap;
        std::memcpy(buf, rx, n);
        rx_len = 0;
        return n;
    }
    std::size_t serial_write(const std::uint8_t*, std::size_t n) {
        sent += std::uint32_t(n);
        return n;
    }
    std::size_t flash_size() { return sizeof flash; }
    bool flash_read(std::size_t offset, std::uint8_t* buf, std::size_t n) {
        if (offset + n > sizeof flash) return false;
        std::memcpy(buf, flash + offset, n);
        return true;
    }
    bool flash_write(std::size_t offset, const std::uint8_t* buf, std::size_t n) {
        if (offset + n > sizeof flash) return false;
        std::memcpy(flash + offset, buf, n);
        return true;
    }
};

FakeBoard g_board;
#ifdef FPIC_APP_FIXED
fpic::App<float, FakeBoard, fpic::FixedSumController<float>> g_app(g_board);
constexpr const char* kName = "app float-fixed\n";
#else
fpic::App<float, FakeBoard> g_app(g_board);
constexpr const char* kName = "app float\n";
#endif

// START: experiment 0 (trajectory), duration 2 s (f32), decimation 1 (u16), little-endian.
void queue_start(FakeBoard& b) {
    std::uint8_t payload[7] = {0};
    const float duration = 2.0f;
    std::memcpy(payload + 1, &duration, 4);
    payload[5] = 1;
    b.rx_len = fpic::frame_encode(fpic::kProtocolVersion, 1, fpic::kStart, payload, 7, b.rx,
                                  sizeof b.rx);
}

}  // namespace

int main() {
    timing::timer_start();
    std::memset(g_board.flash, 0xFF, sizeof g_board.flash);
    timing::Line line;
    line.s(kName).flush();
    g_app.begin();
    g_app.poll();  // the boot HELLO goes out
    queue_start(g_board);
    g_app.poll();
    const bool running = g_app.running();
    const double dt = g_app.dt_us() * 1e-6;
    std::uint32_t lcg = 12345u;
    for (int i = 0; i < kTicks; ++i) {
        // 4π·cos(0.2πt), the App's trajectory, in counts from where START found the motor
        // (the App maps that count to q(0)), 10 ms late, ±1 count of jitter
        const double t = i * dt - 0.01;
        const double c = fpic::reference<double>(fpic::kTrajectory, t < 0 ? 0.0 : t).q -
                         fpic::reference<double>(fpic::kTrajectory, 0.0).q;
        lcg = lcg * 1664525u + 1013904223u;
        g_board.count = std::int32_t(c / fpic::kResolution + (c >= 0 ? 0.5 : -0.5)) +
                        int(lcg >> 30) % 3 - 1;
        const std::uint32_t t0 = timing::timer_now();
        g_app.tick();
        const std::uint32_t t1 = timing::timer_now();
        g_app.poll();
        const std::uint32_t t2 = timing::timer_now();
        line.s("a ").i(i).s(" ").hex(double(g_board.duty)).s(" ").u(t1 - t0).s(" ");
        line.u(t2 - t1).s("\n").flush();
    }
    line.s("A ").u(running ? 1 : 0).s(" ").u(g_board.sent).s(" ").u(kTicks).s("\n").flush();
    const std::uint32_t n = 1000000;
    line.s("calib ").u(timing::calibrate(n)).s(" ").u(2 * n + 2).s("\n").flush();
    timing::write("end\n");
    return 0;
}
