// An outside project that found treecage with find_package and links treecage::deform alone:
// the mean value coordinates of a point in a box sum to one and reproduce the point.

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
    const std::vector<float> point = {0.3f, 0.6f, 0.45f};
    std::vector<float> weights(8);
    treecage::mean_value_coordinates(point, box, triangles, weights);
    double sum = 0.0, reproduced[3] = {0.0, 0.0, 0.0};
    for (std::size_t k = 0; k < 8; ++k) {
        sum += weights[k];
        for (std::size_t axis = 0; axis < 3; ++axis)
            reproduced[axis] += weights[k] * box[3 * k + axis];
    }
    bool good = std::abs(sum - 1.0) < 1e-5;
    for (std::size_t axis = 0; axis < 3; ++axis)
        good = good && std::abs(reproduced[axis] - point[axis]) < 1e-5;
    if (!good) {
        std::printf("weights do not reproduce the point (sum %g)\n", sum);
        return 1;
    }
    std::printf("treecage::deform works from an outside project\n");
    return 0;
}
