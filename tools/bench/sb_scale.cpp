// What OpenCV's SB detector costs on an empty frame at full and reduced resolution: is its
// time in the image filters (which scale with the pixels) or in its tests of candidate seeds
// and boards (which scale with what the background offers)? BENCHMARKS.md "Vision: time".
//
//   g++ -O2 tools/bench/sb_scale.cpp -o /tmp/sb_scale $(pkg-config --cflags --libs opencv4)
//   posewatch synth --background grass --absent 1 --seconds 2 --fps 10 --seed 7 --board 4x5 \
//       --camera configs/camera_640x480.yml --out /tmp/empty-grass
//   taskset -c 0 /tmp/sb_scale 1 /tmp/empty-grass/frames/*.png
//   taskset -c 0 /tmp/sb_scale 0.5 /tmp/empty-grass/frames/*.png
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <vector>

int main(int argc, char** argv) {
    if (argc < 3) {
        std::fprintf(stderr, "usage: sb_scale SCALE FRAME...\n");
        return 2;
    }
    const double scale = std::atof(argv[1]);
    double total_ms = 0.0, max_ms = 0.0;
    int found = 0;
    for (int i = 2; i < argc; i++) {
        cv::Mat gray = cv::imread(argv[i], cv::IMREAD_GRAYSCALE), small;
        if (gray.empty()) {
            std::fprintf(stderr, "%s: not an image\n", argv[i]);
            return 1;
        }
        cv::resize(gray, small, cv::Size(), scale, scale, cv::INTER_AREA);
        std::vector<cv::Point2f> corners;
        auto t0 = std::chrono::steady_clock::now();
        found += cv::findChessboardCornersSB(small, cv::Size(4, 5), corners, 0);
        double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
        total_ms += ms;
        max_ms = ms > max_ms ? ms : max_ms;
    }
    std::printf("scale %.2f: %d frames, %d found, mean %.1f ms, max %.1f ms\n", scale, argc - 2, found,
                total_ms / (argc - 2), max_ms);
}
