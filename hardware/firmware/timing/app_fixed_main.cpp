// The application tick under qemu with the DUE sketch's controller: App<float, FakeBoard,
// FixedSumController<float>> (the integer weighted sum). Same program as app_main.cpp.
#define FPIC_APP_FIXED 1
#include "app_main.cpp"
