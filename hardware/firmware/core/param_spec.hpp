// One entry of the rig's parameter table (hardware/params_table.py: TableEntry), as the generated
// params_generated.hpp states the table. No heap.
#pragma once
#include <cstdint>
#include <limits>

namespace fpic {

enum ParamKind : std::uint8_t { kKindFloat = 0, kKindInt = 1, kKindEnum = 2, kKindChoice = 3 };

struct ParamSpec {
    const char* name;
    ParamKind kind;
    const char* unit;
    double lo;
    bool lo_inc;
    double hi;
    bool hi_inc;
    double def;
    std::uint8_t n_choices;
    const char* const* names;  // enum: choice names
    const double* values;      // choice: allowed values
};

constexpr double kInf = std::numeric_limits<double>::infinity();

}  // namespace fpic
