// Allocator that leaves trivially constructible elements uninitialised on resize: a buffer
// that a parallel loop writes in full right after is then first touched by the threads that
// write it (its page faults spread over them), with no serial zeroing pass in between.
// std::vector<V, NoInit<V>> is otherwise an ordinary vector (construct with arguments, e.g.
// assign(n, value), still initialises).
#pragma once

#include <memory>
#include <new>
#include <utility>
#include <vector>

namespace overseg {

template <class V>
struct NoInit : std::allocator<V> {
    using value_type = V;
    template <class U>
    struct rebind {
        using other = NoInit<U>;
    };
    NoInit() = default;
    template <class U>
    NoInit(const NoInit<U>&) {}
    template <class U, class... A>
    void construct(U* p, A&&... a) {
        if constexpr (sizeof...(A) == 0) ::new (static_cast<void*>(p)) U;
        else ::new (static_cast<void*>(p)) U(std::forward<A>(a)...);
    }
};

template <class V>
using RawVector = std::vector<V, NoInit<V>>;

}  // namespace overseg
