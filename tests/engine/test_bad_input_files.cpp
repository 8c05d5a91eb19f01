// Bad input: every broken file gives an error that names the file and the problem, never a
// crash. Hand-made files live in tests/data (made by tests/data/make_files.py); truncated and
// corrupted ones are cut from a good export here.

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "test_support.hpp"
#include "treecage/engine/gltf_io.hpp"
#include "treecage/engine/tree_io.hpp"

namespace treecage {
namespace {

const std::string data = TREECAGE_TEST_DATA;

// load_tree fails, and the message names `path` and contains `problem`.
void expect_refused(const std::string& path, const std::string& problem,
                    const LoadOptions& options = {}) {
    Result<ImportedTree> loaded = load_tree(path, options);
    ASSERT_FALSE(loaded.ok()) << path << " loaded";
    const std::string& message = loaded.error().message;
    EXPECT_NE(message.find(path), std::string::npos) << "no file name in: " << message;
    EXPECT_NE(message.find(problem), std::string::npos)
        << "got: " << message << "\nexpected: " << problem;
}

std::string read_all(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    std::ostringstream out;
    out << in.rdbuf();
    return out.str();
}

void write_all(const std::string& path, std::string_view bytes) {
    std::ofstream(path, std::ios::binary)
        .write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

TEST(BadInputFiles, MissingFileAndUnknownExtension) {
    expect_refused(data + "/does_not_exist.glb", "no such file");
    expect_refused(data + "/does_not_exist.obj", "no such file");
    expect_refused(data + "/make_files.py", "unknown file type '.py'");
}

TEST(BadInputFiles, GarbageFiles) {
    expect_refused(data + "/garbage.glb", "not a glTF binary");
    expect_refused(data + "/garbage_with_magic.glb", "truncated glTF binary");
    expect_refused(data + "/not_json.gltf", "not a valid glTF file");
    expect_refused(data + "/garbage.obj", "not an OBJ file (binary data");
}

TEST(BadInputFiles, GltfWithBrokenReferences) {
    expect_refused(data + "/index_out_of_range.gltf", "index 2 is 7, out of range (3 vertices)");
    expect_refused(data + "/accessor_overrun.gltf", "overrun buffer view");
    expect_refused(data + "/missing_buffer_view.gltf", "buffer view");
    expect_refused(data + "/missing_bin.gltf", "does_not_exist.bin");
}

TEST(BadInputFiles, NanCoordinates) {
    expect_refused(data + "/nan_position.gltf", "vertex 1 has a NaN or infinite coordinate");
    expect_refused(data + "/nan_vertex.obj", ":2: vertex coordinate is NaN or infinite");
    // Skinned, with NaN vertices that no joint holds: the search for their nearest branch once
    // ran for minutes (a fuzz finding); it must end and the file be refused.
    expect_refused(data + "/../fuzz/regressions/gltf_import/nearest_search_never_ends.gltf",
                   "vertex 6 has a NaN or infinite coordinate");
}

TEST(BadInputFiles, ObjWithBrokenFaces) {
    expect_refused(data + "/index_out_of_range.obj",
                   ":5: face uses vertex 9, but the file has only 3");
    expect_refused(data + "/two_corner_face.obj", ":4: face has 2 corners");
    expect_refused(data + "/bad_number.obj", ":2: cannot read vertex coordinate 'zero'");
}

TEST(BadInputFiles, EmptyMeshes) {
    expect_refused(data + "/no_meshes.gltf", "the mesh is empty");
    expect_refused(data + "/vertices_only.obj", "the mesh is empty");
}

TEST(BadInputFiles, OneBlobSuggestsASkeletonFile) {
    // tests/data/one_blob.obj has its sidecar beside it; alone, it is refused.
    const test::ScratchDir dir("bad-blob");
    std::filesystem::copy_file(data + "/one_blob.obj", dir.file("one_blob.obj"));
    expect_refused(dir.file("one_blob.obj"), "one connected piece");
    expect_refused(dir.file("one_blob.obj"), "skeleton file");
}

TEST(BadInputFiles, BadSkeletonFiles) {
    // The mesh is fine; the skeleton file named for it is not. The message names the
    // skeleton file and what is wrong in it.
    const std::string mesh = data + "/one_blob.obj";
    struct Case {
        const char* file;
        const char* problem;
    };
    for (const Case& c :
         {Case{"cycle.skeleton.json", "the parents form a cycle: 'a' → 'b' → 'a'"},
          Case{"missing_parent.skeleton.json",
               "branch 'limb' names parent 'ghost', which is not a branch in the file"},
          Case{"malformed.skeleton.json", "not valid JSON (at byte"},
          Case{"does_not_exist.skeleton.json", "cannot open"}}) {
        LoadOptions options;
        options.skeleton_path = data + "/" + c.file;
        Result<ImportedTree> loaded = load_tree(mesh, options);
        ASSERT_FALSE(loaded.ok()) << c.file;
        const std::string& message = loaded.error().message;
        EXPECT_NE(message.find(*options.skeleton_path), std::string::npos) << message;
        EXPECT_NE(message.find(c.problem), std::string::npos)
            << "got: " << message << "\nexpected: " << c.problem;
    }
}

// Every prefix of a good .glb is either refused with a message naming the file, or (never, for
// a file whose header gives its length) loaded; nothing crashes. Under ASan this is a fuzz test.
TEST(BadInputFiles, TruncatedGlbIsRefusedAtEveryLength) {
    const test::ScratchDir dir("bad-truncated-glb");
    const std::string good = dir.file("good.glb");
    ASSERT_TRUE(save_tree_glb(test::small_tree(), good).ok());
    const std::string bytes = read_all(good);
    const std::string cut = dir.file("cut.glb");
    std::size_t refused = 0, tried = 0;
    for (std::size_t length = 0; length < bytes.size(); length += (length < 64 ? 1 : 97)) {
        write_all(cut, std::string_view(bytes).substr(0, length));
        Result<ImportedTree> loaded = load_tree(cut);
        ++tried;
        ASSERT_FALSE(loaded.ok()) << "a " << length << "-byte prefix loaded";
        EXPECT_NE(loaded.error().message.find(cut), std::string::npos) << loaded.error().message;
        ++refused;
    }
    EXPECT_EQ(refused, tried);
    write_all(cut, std::string_view(bytes).substr(0, bytes.size() / 2));
    expect_refused(cut, "truncated glTF binary");
}

// Corrupting bytes of the JSON or the binary chunk must not crash the reader: either an error
// naming the file, or a tree that still passed validate().
TEST(BadInputFiles, CorruptedGlbNeverCrashes) {
    const test::ScratchDir dir("bad-corrupt-glb");
    const std::string good = dir.file("good.glb");
    ASSERT_TRUE(save_tree_glb(test::small_tree(), good).ok());
    const std::string bytes = read_all(good);
    const std::string broken = dir.file("broken.glb");
    std::uint32_t state = 12345u;
    auto next = [&] {
        state = state * 1664525u + 1013904223u;
        return state >> 8;
    };
    for (int trial = 0; trial < 300; ++trial) {
        std::string copy = bytes;
        for (int k = 0; k < 1 + trial % 8; ++k) {
            const std::size_t at = 12 + next() % (copy.size() - 12);  // keep the header's magic
            copy[at] = static_cast<char>(next() & 0xff);
        }
        write_all(broken, copy);
        Result<ImportedTree> loaded = load_tree(broken);
        if (!loaded.ok()) {
            EXPECT_NE(loaded.error().message.find(broken), std::string::npos)
                << loaded.error().message;
        }
    }
}

TEST(BadInputFiles, TruncatedGltfJsonAndObj) {
    const test::ScratchDir dir("bad-truncated-text");
    const TreeModel tree = test::small_tree();
    GltfSaveOptions plain;  // a .gltf with its .bin
    ASSERT_TRUE(save_tree_glb(tree, dir.file("good.gltf"), plain).ok());
    const std::string json = read_all(dir.file("good.gltf"));
    write_all(dir.file("cut.gltf"), std::string_view(json).substr(0, json.size() / 3));
    std::filesystem::copy_file(dir.file("good.bin"), dir.file("cut.bin"));
    expect_refused(dir.file("cut.gltf"), "not a valid glTF file");

    // A .bin shorter than the JSON says.
    const std::string bin = read_all(dir.file("good.bin"));
    write_all(dir.file("good.bin"), std::string_view(bin).substr(0, bin.size() / 2));
    expect_refused(dir.file("good.gltf"), dir.file("good.gltf"));

    ObjSaveOptions no_groups;
    no_groups.branch_groups = false;
    ASSERT_TRUE(save_tree_obj(tree, dir.file("good.obj"), no_groups).ok());
    const std::string obj = read_all(dir.file("good.obj"));
    // Cut in the middle of a face line.
    const std::size_t face = obj.rfind("\nf ");
    write_all(dir.file("cut.obj"), std::string_view(obj).substr(0, face + 6));
    Result<ImportedTree> loaded = load_tree(dir.file("cut.obj"));
    ASSERT_FALSE(loaded.ok());
    EXPECT_NE(loaded.error().message.find(dir.file("cut.obj") + ":"), std::string::npos)
        << loaded.error().message;
}

}  // namespace
}  // namespace treecage
