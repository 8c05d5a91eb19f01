#include "treecage/engine/cage_edits.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <sstream>

#include <glm/matrix.hpp>
#include <nlohmann/json.hpp>

namespace treecage {
namespace {

using nlohmann::json;

std::string edit_label(const std::string& where, std::size_t index) {
    return where + ": edit " + std::to_string(index);
}

Result<std::uint32_t> parse_cage_reference(const json& value, const std::string& label,
                                           const CageRig& rig, const TreeModel& model) {
    if (value.is_number_integer()) {
        const auto index = value.get<std::int64_t>();
        if (index < 0 || static_cast<std::size_t>(index) >= rig.cages.size())
            return Error{label + ": cage " + std::to_string(index) +
                         " does not exist (the rig has " + std::to_string(rig.cages.size()) +
                         " cages, 0.." + std::to_string(rig.cages.size() - 1) + ")"};
        return static_cast<std::uint32_t>(index);
    }
    if (value.is_string()) {
        const std::string name = value.get<std::string>();
        for (std::size_t c = 0; c < rig.cages.size(); ++c) {
            const std::uint32_t branch = rig.cages[c].branch;
            if (branch < model.branches.size() && model.branches[branch].name == name)
                return static_cast<std::uint32_t>(c);
        }
        return Error{label + ": no cage is built around a branch named '" + name + "'"};
    }
    return Error{label + ": \"cage\" must be a cage index or a branch name"};
}

Result<glm::vec3> parse_vector(const json& value, const std::string& label, const char* field) {
    if (!value.is_array() || value.size() != 3)
        return Error{label + ": \"" + field + "\" must be an array of 3 numbers"};
    glm::vec3 result;
    for (int i = 0; i < 3; ++i) {
        if (!value[static_cast<std::size_t>(i)].is_number())
            return Error{label + ": \"" + field + "\" must be an array of 3 numbers"};
        const double number = value[static_cast<std::size_t>(i)].get<double>();
        if (!std::isfinite(number))
            return Error{label + ": \"" + field + "\" has a non-finite number"};
        result[i] = static_cast<float>(number);
    }
    return result;
}

Result<std::vector<std::uint32_t>> parse_vertex_selection(const json& edit,
                                                          const std::string& label,
                                                          const CageRig& rig, std::uint32_t cage) {
    const std::uint32_t vertex_count = rig.cages[cage].vertex_count;
    const int selectors =
        int(edit.contains("vertex")) + int(edit.contains("vertices")) + int(edit.contains("ring"));
    if (selectors != 1)
        return Error{label + ": give exactly one of \"vertex\", \"vertices\" or \"ring\""};
    std::vector<std::uint32_t> vertices;
    auto add_vertex = [&](const json& value) -> Status {
        if (!value.is_number_integer()) return Error{label + ": a vertex must be an integer index"};
        const auto index = value.get<std::int64_t>();
        if (index < 0 || index >= static_cast<std::int64_t>(vertex_count))
            return Error{label + ": vertex " + std::to_string(index) + " does not exist (cage " +
                         std::to_string(cage) + " has " + std::to_string(vertex_count) +
                         " vertices)"};
        vertices.push_back(static_cast<std::uint32_t>(index));
        return ok_status();
    };
    if (edit.contains("vertex")) {
        if (Status s = add_vertex(edit["vertex"]); !s) return s.error();
    } else if (edit.contains("vertices")) {
        if (!edit["vertices"].is_array() || edit["vertices"].empty())
            return Error{label + ": \"vertices\" must be a non-empty array of indices"};
        for (const json& value : edit["vertices"])
            if (Status s = add_vertex(value); !s) return s.error();
    } else {
        const json& ring = edit["ring"];
        const int segments = rig.cages[cage].segments;
        int slice = -1;
        if (ring.is_string() && ring.get<std::string>() == "top")
            slice = segments;
        else if (ring.is_string() && ring.get<std::string>() == "bottom")
            slice = 0;
        else if (ring.is_number_integer())
            slice = static_cast<int>(ring.get<std::int64_t>());
        else
            return Error{label + ": \"ring\" must be \"top\", \"bottom\" or a slice index"};
        vertices = cage_ring_vertices(rig, cage, slice);
        if (vertices.empty())
            return Error{label + ": ring " + ring.dump() + " does not exist (cage " +
                         std::to_string(cage) + " has slices 0.." + std::to_string(segments) + ")"};
    }
    return vertices;
}

}  // namespace

std::vector<std::uint32_t> cage_ring_vertices(const CageRig& rig, std::uint32_t cage, int slice) {
    const Cage& c = rig.cages[cage];
    if (slice < 0 || slice > c.segments) return {};
    const std::span<const float> vertices = rig.cage_vertices(cage);
    // Slices are evenly spaced along the axis: the slice of a vertex is its rounded position.
    const float lower = c.box.lower.z, extent = c.box.extent().z;
    std::vector<std::uint32_t> ring;
    for (std::uint32_t k = 0; k < c.vertex_count; ++k) {
        const glm::vec3 p{vertices[3 * k], vertices[3 * k + 1], vertices[3 * k + 2]};
        const float along = (c.box.to_frame(p).z - lower) / extent;
        if (std::lround(along * static_cast<float>(c.segments)) == slice) ring.push_back(k);
    }
    return ring;
}

Result<std::vector<CageEdit>> parse_cage_edits(std::string_view json_text, const std::string& where,
                                               const CageRig& rig, const TreeModel& model) {
    json document;
    try {
        document = json::parse(json_text);
    } catch (const json::parse_error& error) {
        return Error{where + ": not valid JSON at byte " + std::to_string(error.byte) + ": " +
                     error.what()};
    } catch (const json::out_of_range& error) {  // a number too large for a double: 1e99999
        return Error{where + ": not valid JSON: " + error.what()};
    }
    if (!document.is_object() || !document.contains("edits") || !document["edits"].is_array())
        return Error{where + ": expected an object with an \"edits\" array (docs/cage-edits.md)"};
    std::vector<CageEdit> edits;
    for (std::size_t i = 0; i < document["edits"].size(); ++i) {
        const json& entry = document["edits"][i];
        const std::string label = edit_label(where, i);
        if (!entry.is_object()) return Error{label + ": must be an object"};
        if (!entry.contains("cage")) return Error{label + ": missing \"cage\""};
        Result<std::uint32_t> cage = parse_cage_reference(entry["cage"], label, rig, model);
        if (!cage) return cage.error();
        Result<std::vector<std::uint32_t>> vertices =
            parse_vertex_selection(entry, label, rig, *cage);
        if (!vertices) return vertices.error();
        const bool has_position = entry.contains("position"), has_offset = entry.contains("offset");
        if (has_position == has_offset)
            return Error{label + ": give exactly one of \"position\" or \"offset\""};
        CageEdit edit;
        edit.cage = *cage;
        edit.vertices = std::move(vertices).value();
        edit.kind = has_position ? CageEdit::Kind::position : CageEdit::Kind::offset;
        if (has_position && edit.vertices.size() != 1)
            return Error{label + ": \"position\" moves one vertex; use \"offset\" for " +
                         std::to_string(edit.vertices.size()) + " vertices"};
        Result<glm::vec3> value = parse_vector(entry[has_position ? "position" : "offset"], label,
                                               has_position ? "position" : "offset");
        if (!value) return value.error();
        edit.value = *value;
        edits.push_back(std::move(edit));
    }
    return edits;
}

Result<std::vector<CageEdit>> read_cage_edits(const std::string& path, const CageRig& rig,
                                              const TreeModel& model) {
    std::ifstream in(path, std::ios::binary);
    if (!in) return Error{path + ": cannot open the edits file"};
    std::ostringstream text;
    text << in.rdbuf();
    return parse_cage_edits(text.str(), path, rig, model);
}

std::string cage_edits_json(std::span<const CageEdit> edits) {
    json list = json::array();
    for (const CageEdit& edit : edits) {
        json entry;
        entry["cage"] = edit.cage;
        entry["vertices"] = edit.vertices;
        entry[edit.kind == CageEdit::Kind::position ? "position" : "offset"] = {
            edit.value.x, edit.value.y, edit.value.z};
        list.push_back(entry);
    }
    return json{{"edits", list}}.dump(2) + "\n";
}

void apply_cage_edits(std::span<const CageEdit> edits, const CageCarrier& carrier,
                      std::span<float> offsets) {
    std::vector<float> positions(offsets.size());
    std::vector<CarriedFrame> frames(carrier.cage_count());
    for (const CageEdit& edit : edits) {
        // Where the cage is carried now, given every edit so far (its parents' included).
        carrier.carry(offsets, positions, frames);
        const CarriedFrame& frame = frames[edit.cage];
        const glm::mat3 to_frame = glm::transpose(frame.rotation) / frame.scale;
        for (std::uint32_t k : edit.vertices) {
            const std::size_t at = 3 * std::size_t{carrier.first_vertex(edit.cage) + k};
            const glm::vec3 now(positions[at], positions[at + 1], positions[at + 2]);
            const glm::vec3 move =
                edit.kind == CageEdit::Kind::offset ? edit.value : edit.value - now;
            const glm::vec3 local = to_frame * move;
            for (int axis = 0; axis < 3; ++axis)
                offsets[at + static_cast<std::size_t>(axis)] += local[axis];
        }
    }
}

}  // namespace treecage
