#pragma once
// Parameter checks shared by the sim's settings: every message names the field, its value, the
// valid range and the unit, e.g. "wind.gusts.rate = -1 is out of range [0, 10] 1/s".

#include <cmath>
#include <sstream>
#include <string>

#include "treecage/model/result.hpp"

namespace treecage::detail {

template <class... Parts>
Error field_error(const std::string& where, const char* field, const Parts&... parts) {
    std::ostringstream out;
    out << where << "." << field << " ";
    (out << ... << parts);
    return Error{out.str()};
}

/// lo ≤ x ≤ hi (lo < x when open_low), x finite.
inline Status check_range(const std::string& where, const char* field, double x, double lo,
                          double hi, bool open_low, const char* unit) {
    if (!std::isfinite(x) || (open_low ? x <= lo : x < lo) || x > hi)
        return field_error(where, field, "= ", x, " is out of range ", open_low ? "(" : "[", lo,
                           ", ", hi, "] ", unit);
    return ok_status();
}

}  // namespace treecage::detail
