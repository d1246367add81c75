// fpic firmware for the Arduino DUE (board "Arduino Due (Native USB Port)", core arduino:sam):
// the application of src/fpic/app.hpp (parameter table, protocol, storage, experiments) on the
// board binding of due_board.cpp. Build and flash: README.md (the sketch folder is staged with
// the core headers in src/fpic/ by hardware/firmware/build.py stage_due_sketch).
//
// Control period: the TC1 timer interrupt latches the encoder count every dt (4 ms by default;
// dt ∈ {1, 1.5, 2, 4} ms from the parameter table) and the loop runs App::tick() on it, then
// App::poll() (USB serial in and out, the host watchdog). The period is re-armed when dt
// changes while no experiment runs.
#include "due_board.hpp"
#include "src/fpic/app.hpp"

namespace {
due::Board board;
// The integer weighted sum (FixedSumController): ~0.2-0.4 ms per tick at H = 350 on the SAM3X
// instead of ~1-2 ms with the soft-float sum (bench/bench_firmware_timing.py).
fpic::App<float, due::Board, fpic::FixedSumController<float>> app(board);
bool was_running = false;
}  // namespace

void setup() {
    board.begin();
    app.begin();
    board.start_ticks(app.dt_us());
}

void loop() {
    if (board.begin_tick()) {
        app.tick();
        board.end_tick();
    }
    app.poll();
    const bool running = app.running();
    if (running && !was_running) board.clear_stall();  // a new experiment may drive again
    if (!running && app.dt_us() != board.tick_period_us()) board.start_ticks(app.dt_us());
    was_running = running;
}
