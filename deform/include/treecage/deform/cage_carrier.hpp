#pragma once
// How a child cage follows its parent: rigidly (plus uniform scale), so that a limb keeps its
// shape when the trunk bends, and its base stays where the trunk's deformation puts it.
//
// The binding carries a child cage linearly: each of its vertices goes where the parent cage's
// MVC field sends it (D_c = d_c + M_c·D_parent, binding.hpp). That field is smooth but not
// rigid: a bent trunk shears and stretches every limb cage, and with it the limb — whatever w
// is, because the local cage then deforms the limb by the same field. The paper's promise, that
// local cages "preserve local details", needs the local cage's *shape* to be carried instead:
//     P_c,k = b'_c + s_c R_c (r_c,k − b_c + o_c,k)
// with r_c,k the rest cage vertices, b_c the branch's base (the cage frame's origin),
// b'_c = Σ_j a_j P_parent,j the base carried by the parent's MVC field (so the junction follows
// the trunk's surface), and s_c R_c the similarity that best fits the linearly carried vertices
// (Umeyama: the rotation of the polar decomposition and the least-squares uniform scale).
// o_c,k is the cage vertex's own offset in the cage's carried frame: what an edit or the spring
// simulation adds. The root cage has no parent: P_root,k = r_root,k + o_root,k (world frame).
//
// The result is absolute cage positions; controls_from_cage_positions() turns them into the
// deformer's controls, so the binding's folded weights and the DeformJob stay as they are.

#include <cstddef>
#include <span>
#include <vector>

#include <glm/mat3x3.hpp>
#include <glm/vec3.hpp>

#include "treecage/deform/binding.hpp"
#include "treecage/deform/cage_rig.hpp"
#include "treecage/model/result.hpp"

namespace treecage {

/// Where a cage's carried frame is for one frame: x_world = anchor + scale·rotation·x_frame,
/// x_frame measured from the cage's rest base. Identity at rest.
struct CarriedFrame {
    glm::mat3 rotation{1.0f};
    float scale = 1.0f;
    glm::vec3 anchor{0.0f};       ///< b'_c, the carried base
    glm::vec3 rest_anchor{0.0f};  ///< b_c, the base at rest
};

/// How child cages follow their parents.
enum class CarryMode {
    similarity,  ///< rigid + uniform scale (the default: limbs keep their shape)
    linear,      ///< the parent's MVC field as it is (the binding's own carrying)
};

/// Precomputed carrying of a rig: per child cage the MVC weights of its base in the parent.
/// Immutable after build; carry() allocates nothing.
class CageCarrier {
public:
    /// Errors: a rig and binding that do not match (cage counts or layouts).
    static Result<CageCarrier> build(const CageRig& rig, const Binding& binding,
                                     CarryMode mode = CarryMode::similarity);

    std::size_t cage_count() const { return frames_rest_.size(); }
    std::size_t vertex_count() const { return rest_.size() / 3; }
    CarryMode mode() const { return mode_; }
    /// Flat index of cage c's first vertex in the #K×3 layout.
    std::uint32_t first_vertex(std::size_t cage) const {
        return binding_->cages()[cage].first_control;
    }

    /// Absolute positions of all cage vertices for the given offsets. offsets and
    /// cage_positions: #K×3 (the rig's flat layout), caller-allocated, not overlapping; frames:
    /// #cages, or empty if not wanted. Root offsets are world-frame displacements; a child's are
    /// in its carried frame (for CarryMode::linear: world-frame displacements from the linearly
    /// carried position, i.e. the binding's controls). Zero offsets give the rest cages.
    void carry(std::span<const float> offsets, std::span<float> cage_positions,
               std::span<CarriedFrame> frames = {}) const;

    /// carry(), then the deformer's controls for those positions. scratch: #K×3.
    void controls(std::span<const float> offsets, std::span<float> scratch,
                  std::span<float> controls) const;

private:
    const Binding* binding_ = nullptr;
    CarryMode mode_ = CarryMode::similarity;
    std::vector<float> rest_;                    // #K×3, the rest cage vertices
    std::vector<CarriedFrame> frames_rest_;      // per cage, the rest frame (its base)
    std::vector<std::uint32_t> anchor_offsets_;  // #cages + 1, into anchor_weights_
    std::vector<float> anchor_weights_;          // per child cage: MVC of its base in the parent
};

}  // namespace treecage
