// An outside project that found treecage with find_package and links treecage::deform alone:
// the mean value coordinates of a box's centre are 1/8 each, and they reproduce the point.

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <vector>

#include <treecage/deform/mean_value_coordinates.hpp>

int main() {
    const std::vector<float> box = {0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0,
                                    0, 0, 1, 1, 0, 1, 1, 1, 1, 0, 1, 1};
    const std::vector<std::uint32_t> triangles = {0, 2, 1, 0, 3, 2, 4, 5, 6, 4, 6, 7,
                                                  0, 1, 5, 0, 5, 4, 1, 2, 6, 1, 6, 5,
                                                  2, 3, 7, 2, 7, 6, 3, 0, 4, 3, 4, 7};
    const treecage::Status valid = treecage::validate_cage(box, triangles, "box");
    if (!valid) {
        std::printf("%s\n", valid.error().message.c_str());
        return 1;
    }
    const std::vector<float> point = {0.5f, 0.5f, 0.5f};
    std::vector<float> weights(8);
    treecage::mean_value_coordinates(point, box, triangles, weights);
    for (float w : weights)
        if (std::abs(w - 0.125f) > 1e-5f) {
            std::printf("unexpected weight %g\n", static_cast<double>(w));
            return 1;
        }
    std::printf("treecage::deform works from an outside project\n");
    return 0;
}
