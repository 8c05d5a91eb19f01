#pragma once
// A hidden GL context for the viewer tests. Without a display a test is skipped, with a message
// that says why and how to run it, unless TREECAGE_REQUIRE_DISPLAY is set (CI sets it and runs
// the tests under Xvfb), in which case it fails: CI must not pass with GL broken.

#include <cstdlib>
#include <optional>
#include <string>

#include <gtest/gtest.h>

#include "treecage/viewer/gl_context.hpp"

namespace treecage::test {

inline bool display_required() {
    const char* value = std::getenv("TREECAGE_REQUIRE_DISPLAY");
    return value != nullptr && *value != '\0' && std::string(value) != "0";
}

}  // namespace treecage::test

/// Declares `GlContext name` (current) or ends the test: skipped without a display, failed when
/// TREECAGE_REQUIRE_DISPLAY is set.
#define TREECAGE_OPEN_GL_OR_SKIP(name, width, height)                                              \
    ::treecage::Result<::treecage::GlContext> name##_opened =                                      \
        ::treecage::GlContext::create({width, height, false, "treecage test", false});             \
    if (!name##_opened) {                                                                          \
        if (::treecage::test::display_required())                                                  \
            FAIL() << "TREECAGE_REQUIRE_DISPLAY is set but no GL context opens: "                  \
                   << name##_opened.error().message;                                               \
        GTEST_SKIP() << "no display, GL test skipped (" << name##_opened.error().message           \
                     << "). Run under `xvfb-run -a`; set TREECAGE_REQUIRE_DISPLAY=1 to make this " \
                        "a failure.";                                                              \
    }                                                                                              \
    ::treecage::GlContext& name = name##_opened.value();                                           \
    (void)name
