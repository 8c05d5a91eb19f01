#pragma once
// Fallible operations return Result<T>: a value, or an Error that says what was wrong and where.

#include <cassert>
#include <string>
#include <utility>
#include <variant>

namespace treecage {

/// What went wrong, phrased for the user: "birch.glb: accessor 3: index 912 out of range (412)".
struct Error {
    std::string message;
};

/// A value or an Error. Programmer mistakes assert; bad input comes back as an Error.
template <class T>
class [[nodiscard]] Result {
public:
    Result(T value) : state_(std::move(value)) {}
    Result(Error error) : state_(std::move(error)) {}

    bool ok() const { return state_.index() == 0; }
    explicit operator bool() const { return ok(); }

    T& value() & {
        assert(ok());
        return std::get<0>(state_);
    }
    const T& value() const& {
        assert(ok());
        return std::get<0>(state_);
    }
    T&& value() && {
        assert(ok());
        return std::get<0>(std::move(state_));
    }
    T* operator->() { return &value(); }
    const T* operator->() const { return &value(); }
    T& operator*() & { return value(); }
    const T& operator*() const& { return value(); }

    const Error& error() const {
        assert(!ok());
        return std::get<1>(state_);
    }

private:
    std::variant<T, Error> state_;
};

/// Result of an operation that has no value to return.
struct Ok {};
using Status = Result<Ok>;

inline Status ok_status() {
    return Ok{};
}

}  // namespace treecage
