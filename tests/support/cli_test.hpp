#pragma once
// Running the built `treecage` program from a test, as a user would. TREECAGE_CLI (the
// program's path) is defined for every test executable by tests/CMakeLists.txt.

#include <string>

#include "test_support.hpp"

namespace treecage::test {

/// Runs `treecage <arguments>` and captures its exit code and output.
inline CommandResult treecage(const std::string& arguments) {
    return run_command(std::string(TREECAGE_CLI) + " " + arguments);
}

/// True when `text` contains `fragment`.
inline bool contains(const std::string& text, const std::string& fragment) {
    return text.find(fragment) != std::string::npos;
}

}  // namespace treecage::test
