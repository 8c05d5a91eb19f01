// libFuzzer harness: cage-edit JSON through parse_cage_edits() against a fixed rig (a generated
// apple at low detail, cages three levels deep, so that branch names and rings resolve), and
// edits that parse applied with apply_cage_edits(). Every parsed edit must name an existing
// cage and vertices of it.

#include <vector>

#include "fuzz_support.hpp"
#include "treecage/deform/binding.hpp"
#include "treecage/deform/cage_carrier.hpp"
#include "treecage/engine/cage_edits.hpp"
#include "treecage/engine/generator.hpp"

namespace {

// Built in place and never moved: the carrier keeps references to the rig and the binding.
struct Rigged {
    treecage::TreeModel model;
    treecage::CageRig rig;
    treecage::Binding binding;
    treecage::CageCarrier carrier;

    Rigged()
        : model(make_tree()),
          rig(treecage::build_cage_rig(model, {3, 2, 0.05f}).value()),
          binding(treecage::build_binding(model.mesh, rig, treecage::BindOptions{}).value()),
          carrier(treecage::CageCarrier::build(rig, binding).value()) {}

    static treecage::TreeModel make_tree() {
        treecage::GenerateOptions options;
        options.detail = 0.1f;
        options.leaves = false;
        return treecage::generate_tree(treecage::preset_parameters("apple").value(), options)
            .value();
    }
};

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    using namespace treecage;
    static const Rigged r;
    const std::string_view text(reinterpret_cast<const char*>(data), size);
    Result<std::vector<CageEdit>> edits = parse_cage_edits(text, "fuzz.json", r.rig, r.model);
    if (!edits) return 0;
    for (const CageEdit& edit : *edits) {
        fuzz::require(edit.cage < r.rig.cages.size() && !edit.vertices.empty());
        for (std::uint32_t k : edit.vertices)
            fuzz::require(k < r.rig.cages[edit.cage].vertex_count);
    }
    std::vector<float> offsets(3 * r.carrier.vertex_count(), 0.0f);
    apply_cage_edits(*edits, r.carrier, offsets);
    return 0;
}
