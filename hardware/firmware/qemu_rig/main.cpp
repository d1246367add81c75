// The rig's firmware on qemu's mps2-an385: App<float, QemuBoard, FixedSumController<float>>
// (what the DUE sketch runs) on the board of board.hpp, whose UART0 qemu puts on a
// pseudo-terminal (-serial pty), so the host's tools (hardware/client.py, fpic rig export/run)
// talk to the Cortex-M3 build of the firmware. The motor is emulated inside the image.
//
// The loop: poll() (serial in and out, the watchdog) every turn; while an experiment runs, one
// control period per turn — tick() then the plant advanced by dt — as fast as qemu goes
// (virtual time, as the Python emulator's fast mode), but only while the output queue has room
// for the telemetry, so that a host reading slowly slows the experiment instead of losing
// samples. Linked with timing/startup.cpp and timing/mps2_an385.ld (build.build_qemu_rig_image).
#include <cstddef>
#include <cstdint>

#include "../core/app.hpp"
#include "board.hpp"

namespace {

// Ticks wait while more than this many bytes await the link (the app drops telemetry when
// fewer than kTelemetryReserve of its kTxBuffer bytes are free).
constexpr std::size_t kTickBacklog = fpic::kTxBuffer / 2;

qemu_rig::QemuBoard g_board;
fpic::App<float, qemu_rig::QemuBoard, fpic::FixedSumController<float>> g_app(g_board);

}  // namespace

int main() {
    g_board.init();
    g_app.begin();
    bool was_running = false;
    for (;;) {
        g_board.set_running(was_running);
        g_app.poll();
        const bool running = g_app.running();
        if (running && !was_running) g_board.configure(g_app.table()[fpic::kP_dt]);
        if (running && g_app.tx_pending() <= kTickBacklog) {
            g_app.tick();
            g_board.advance();
        }
        was_running = g_app.running();
    }
}
