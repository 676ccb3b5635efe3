// A C++ consumer of the livehps daemon through the C client library (include/livehps.h):
// prints every frame as one JSON line in the format of `livehps echo --json` (results.jsonl),
// or with --layout the sizes and field offsets this compiler gives the header's structs.
//
//   g++ -std=c++17 -O2 -I clients/c/include clients/c/examples/echo.cpp
//       -L target/debug -llivehps_c -Wl,-rpath,$PWD/target/debug -o livehps-echo-cpp
//   ./livehps-echo-cpp --sensor default --idle-timeout 5

#include <livehps.h>

#include <chrono>
#include <csignal>
#include <cstddef>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <string>

namespace {

volatile std::sig_atomic_t g_stop = 0;

void on_signal(int) { g_stop = 1; }

// Shortest text that reads back as the same float (what Rust's formatter prints).
std::string num(float v) {
    char buf[32];
    for (int prec = 1; prec <= 9; ++prec) {
        std::snprintf(buf, sizeof buf, "%.*g", prec, static_cast<double>(v));
        if (std::strtof(buf, nullptr) == v) break;
    }
    return buf;
}

std::string floats(const float* v, std::size_t n) {
    std::string s = "[";
    for (std::size_t i = 0; i < n; ++i) {
        if (i) s += ",";
        s += num(v[i]);
    }
    return s + "]";
}

std::string vec3s(const float (*v)[3], std::size_t n) {
    std::string s = "[";
    for (std::size_t i = 0; i < n; ++i) {
        if (i) s += ",";
        s += floats(v[i], 3);
    }
    return s + "]";
}

std::string name(std::size_t (*fn)(uint32_t, char*, std::size_t), uint32_t code) {
    char buf[32];
    fn(code, buf, sizeof buf);
    return buf;
}

std::string frame_json(const LivehpsHumanFrame& f) {
    std::string s = "{\"frame_id\":" + std::to_string(f.frame_id) +
                    ",\"timestamp_ns\":" + std::to_string(f.timestamp_ns) +
                    ",\"latency_ns\":" + std::to_string(f.latency_ns) +
                    ",\"frame\":\"" + name(livehps_frame_name, f.frame) +
                    "\",\"mount_source\":\"" + name(livehps_mount_source_name, f.mount_source) +
                    "\",\"sensor_to_world\":" + floats(f.sensor_to_world, 16) + ",\"persons\":[";
    uint32_t n = f.n_persons < LIVEHPS_MAX_PERSONS ? f.n_persons : LIVEHPS_MAX_PERSONS;
    for (uint32_t i = 0; i < n; ++i) {
        const LivehpsPerson& p = f.persons[i];
        if (i) s += ",";
        s += "{\"track_id\":" + std::to_string(p.track_id) +
             ",\"num_points\":" + std::to_string(p.num_points) +
             ",\"confidence\":" + num(p.confidence) +
             ",\"pose_aa\":" + floats(&p.pose_aa[0][0], LIVEHPS_NUM_JOINTS * 3) +
             ",\"betas\":" + floats(p.betas, LIVEHPS_NUM_BETAS) +
             ",\"translation\":" + floats(p.translation, 3) +
             ",\"joints\":" + vec3s(p.joints, LIVEHPS_NUM_JOINTS) + "}";
    }
    return s + "]}";
}

void print_layout() {
#define OFF(T, f) "\"" #f "\":" + std::to_string(offsetof(T, f))
    std::string person = "{\"size\":" + std::to_string(sizeof(LivehpsPerson)) + ",\"offsets\":{" +
                         OFF(LivehpsPerson, track_id) + "," + OFF(LivehpsPerson, num_points) +
                         "," + OFF(LivehpsPerson, confidence) + "," +
                         OFF(LivehpsPerson, window_frames) + "," + OFF(LivehpsPerson, pose_aa) +
                         "," + OFF(LivehpsPerson, rotmats) + "," + OFF(LivehpsPerson, betas) +
                         "," + OFF(LivehpsPerson, translation) + "," +
                         OFF(LivehpsPerson, joints) + "}}";
    std::string frame =
        "{\"size\":" + std::to_string(sizeof(LivehpsHumanFrame)) + ",\"offsets\":{" +
        OFF(LivehpsHumanFrame, layout_version) + "," + OFF(LivehpsHumanFrame, n_persons) + "," +
        OFF(LivehpsHumanFrame, sensor_id) + "," + OFF(LivehpsHumanFrame, frame_id) + "," +
        OFF(LivehpsHumanFrame, timestamp_ns) + "," + OFF(LivehpsHumanFrame, latency_ns) + "," +
        OFF(LivehpsHumanFrame, persons) + "," + OFF(LivehpsHumanFrame, frame) + "," +
        OFF(LivehpsHumanFrame, mount_source) + "," + OFF(LivehpsHumanFrame, sensor_to_world) +
        "}}";
#undef OFF
    std::printf("{\"layout_version\":%u,\"Person\":%s,\"HumanFrame\":%s}\n",
                LIVEHPS_LAYOUT_VERSION, person.c_str(), frame.c_str());
}

int usage() {
    std::fprintf(stderr, "usage: livehps-echo-cpp [--sensor NAME] [--idle-timeout S] [--layout]\n");
    return 2;
}

}  // namespace

int main(int argc, char** argv) {
    std::string sensor = "default";
    double idle_timeout = 0;  // 0: wait forever
    for (int i = 1; i < argc; ++i) {
        std::string a = argv[i];
        if (a == "--layout") {
            print_layout();
            return 0;
        } else if (a == "--sensor" && i + 1 < argc) {
            sensor = argv[++i];
        } else if (a == "--idle-timeout" && i + 1 < argc) {
            idle_timeout = std::atof(argv[++i]);
            if (!(idle_timeout > 0)) return usage();
        } else {
            return usage();
        }
    }
    std::signal(SIGINT, on_signal);
    std::signal(SIGTERM, on_signal);

    char err[512] = "";
    std::unique_ptr<LivehpsSubscriber, void (*)(LivehpsSubscriber*)> sub(
        livehps_subscriber_open(sensor.c_str(), err, sizeof err), livehps_subscriber_close);
    if (!sub) {
        std::fprintf(stderr, "livehps-echo-cpp: %s\n", err);
        return 1;
    }
    // One frame is ~48 KB: on the heap, not the stack.
    auto frame = std::make_unique<LivehpsHumanFrame>();
    using clock = std::chrono::steady_clock;
    auto last = clock::now();
    bool any = false;
    while (!g_stop) {
        int r = livehps_subscriber_next(sub.get(), 200, frame.get());
        if (r == LIVEHPS_ERROR) {
            if (g_stop) break;  // a signal interrupted the wait
            std::fprintf(stderr, "livehps-echo-cpp: %s\n", livehps_subscriber_error(sub.get()));
            return 1;
        }
        if (r == LIVEHPS_FRAME) {
            if (frame->layout_version != LIVEHPS_LAYOUT_VERSION) {
                std::fprintf(stderr, "livehps-echo-cpp: frame layout %u, this build knows %u\n",
                             frame->layout_version, LIVEHPS_LAYOUT_VERSION);
                return 1;
            }
            std::printf("%s\n", frame_json(*frame).c_str());
            std::fflush(stdout);
            any = true;
            last = clock::now();
        } else if (any && idle_timeout > 0 &&
                   std::chrono::duration<double>(clock::now() - last).count() > idle_timeout) {
            break;
        }
    }
    if (uint64_t d = livehps_subscriber_dropped(sub.get())) {
        std::fprintf(stderr, "livehps-echo-cpp: %llu frames dropped (taken too slowly)\n",
                     static_cast<unsigned long long>(d));
    }
    return 0;
}
