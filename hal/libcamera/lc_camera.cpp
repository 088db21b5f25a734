/* The libcamera camera (lc_camera.h): the project's only C++, kept behind an extern "C" API.
 * Everything that allocates (manager, configuration, buffers, requests, mappings, the control
 * list) happens in init and configure; a capture only starts, queues, waits, copies, stops.
 * The controls go in the start list alone, built once at configure with every key it will hold;
 * set_exposure and set_gain overwrite its values in place (same keys, same sizes: no new node,
 * no new storage), and requests carry no controls, so Request::reuse() has nothing to free.
 * libcamera itself allocates inside its calls (start() copies the list from 0.5 on), which this
 * file cannot change. The decisions (format asked, format returned, controls, limits) are
 * lc_format.c's plain functions. Versions: Debian 12's 0.0.3, Debian 13's 0.4, the Raspberry Pi
 * fork's 0.3 and later; LIBCAMERA_VERSION_* guards what differs. No exception leaves this file:
 * each C entry catches. */
#include "lc_camera.h"
#include "lc_format.h"
#include "lc_unpack.h"
#include "pc_limits.h"

#include <linux/dma-buf.h>
#include <sys/ioctl.h>
#include <sys/mman.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdarg>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include <libcamera/libcamera.h>
#include <libcamera/version.h>

namespace lc = libcamera;

/* SensorConfiguration (the sensor mode: bit depth and output size) from 0.2 (the Raspberry Pi
 * fork's 0.1.0+rpt too); ExposureTimeMode and AnalogueGainMode from 0.5. */
#define LC_AT_LEAST(maj, min)                                                                      \
    (LIBCAMERA_VERSION_MAJOR > (maj) ||                                                           \
     (LIBCAMERA_VERSION_MAJOR == (maj) && LIBCAMERA_VERSION_MINOR >= (min)))
#define LC_HAS_SENSOR_CONFIG LC_AT_LEAST(0, 2)
#define LC_HAS_EXPOSURE_MODE LC_AT_LEAST(0, 5)

namespace {

constexpr uint32_t kDefaultTimeoutMs = 10000; /* a capture asked with timeout 0 */
constexpr int kMaxWrongFrames = 8;            /* frames not at our exposure before -ERANGE */

hal_libcamera_test_options g_test = {nullptr, 0, 0}; /* test-only (lc_camera.h) */

bool near(double got, double want, double rel, double abs_tol)
{
    return std::fabs(got - want) <= std::max(rel * want, abs_tol);
}

struct Mapping {
    uint8_t *addr = nullptr;
    size_t map_len = 0;   /* whole mapping, from the dmabuf's start */
    size_t offset = 0;    /* the plane inside it */
    size_t plane_len = 0;
    int fd = -1;
};

/* CPU access to a dmabuf is bracketed by sync ioctls; a buffer that is no dmabuf says ENOTTY. */
void dmabuf_sync(int fd, uint64_t flags)
{
    struct dma_buf_sync s = {};
    s.flags = flags | DMA_BUF_SYNC_READ;
    while (ioctl(fd, DMA_BUF_IOCTL_SYNC, &s) == -1 && errno == EINTR)
        ;
}

/* Why the last call that failed failed, for the firmware's message (one camera per process). */
char g_last_error[384] = "";

int why(int rc, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
int why(int rc, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(g_last_error, sizeof g_last_error, fmt, ap);
    va_end(ap);
    return rc;
}

int why_text(int rc, const char *text)
{
    return why(rc, "libcamera: %s", text);
}

class LcCamera {
public:
    ~LcCamera() { shutdown(); }
    int open(const hal_libcamera_config &cfg, char *err, size_t n);
    int configure(uint32_t w, uint32_t h, hal_pixfmt f, char *err, size_t n);
    int get_info(hal_camera_info *info) const;
    int set_exposure(uint32_t us);
    int set_gain(double g);
    int capture(void *buf, size_t bytes, uint32_t timeout_ms, hal_frame_info *info);
    void shutdown();
    const std::string &id() const { return id_; }

private:
    void on_complete(lc::Request *r);
    void unconfigure();
    int choose_format(lc::StreamConfiguration &sc, std::string &asked, int &bayer, char *err,
                      size_t n);
    int validate_and_configure(uint32_t w, uint32_t h, char *err, size_t n);
    int read_controls(char *err, size_t n);
    int allocate(uint32_t h, char *err, size_t n);
    void fill_start_controls();
    bool frame_matches(const lc::ControlList &md) const;
    int copy_out(lc::Request *r, const lc::FrameBuffer *fb, void *buf, size_t bytes,
                 hal_frame_info *info);
    std::string formats_offered(const lc::StreamFormats &sf) const;

    std::unique_ptr<lc::CameraManager> cm_;
    std::shared_ptr<lc::Camera> cam_;
    bool acquired_ = false, connected_ = false, configured_ = false;
    lc_control_plan plan_ = {};
    std::unique_ptr<lc::CameraConfiguration> config_;
    std::unique_ptr<lc::FrameBufferAllocator> alloc_;
    lc::Stream *stream_ = nullptr;
    std::vector<std::unique_ptr<lc::Request>> requests_;
    std::vector<Mapping> maps_;
    std::unique_ptr<lc::ControlList> start_controls_;
    lc_layout layout_ = {};
    uint32_t cfa_ = HAL_CFA_NONE; /* the returned raw format's Bayer order */
    uint32_t width_ = 0, height_ = 0, stride_ = 0, bit_depth_ = 12;
    uint32_t max_w_ = 0, max_h_ = 0;
    int64_t exposure_min_ = 0, exposure_max_ = 0;   /* after configure(), for the mode */
    double gain_min_ = 0.0, gain_max_ = 0.0;
    std::vector<uint32_t> board_exposures_;
    std::string exposures_key_ = "exposure_us";
    double board_gain_ = 1.0;
    uint32_t exposure_us_ = 10000;
    double gain_ = 1.0;
    std::string id_, model_;
    std::mutex mu_;
    std::condition_variable cv_;
    std::vector<lc::Request *> done_; /* completed, not yet looked at; capacity fixed at configure */
};

int LcCamera::open(const hal_libcamera_config &cfg, char *err, size_t n)
{
    /* libcamera's INFO and WARN lines would bury our one-line errors. Its logger reads this
     * variable once, when first used, so it is set (if the user has not) before any call. */
    setenv("LIBCAMERA_LOG_LEVELS", "*:ERROR", 0);
    bit_depth_ = cfg.bit_depth;
    if (bit_depth_ < 8 || bit_depth_ > 16)
        return hal_errf(-EINVAL, err, n, "libcamera: bit depth %u, expected 8 to 16", bit_depth_);
    if (cfg.exposures_us && cfg.n_exposures)
        board_exposures_.assign(cfg.exposures_us, cfg.exposures_us + cfg.n_exposures);
    if (cfg.exposures_key)
        exposures_key_ = cfg.exposures_key;
    board_gain_ = cfg.analogue_gain > 0.0 ? cfg.analogue_gain : 1.0;
    cm_ = std::make_unique<lc::CameraManager>();
    int rc = cm_->start();
    if (rc)
        return hal_errf(rc < 0 ? rc : -EIO, err, n, "libcamera: the camera manager did not start: %s",
                     std::strerror(rc < 0 ? -rc : EIO));
    {
        std::vector<std::shared_ptr<lc::Camera>> cams = cm_->cameras();
        if (cams.empty())
            return hal_errf(-ENODEV, err, n, "no camera found; libcamera sees 0 cameras");
        if (cfg.camera_id && cfg.camera_id[0]) {
            cam_ = cm_->get(cfg.camera_id);
            if (!cam_) {
                std::string ids;
                for (const auto &c : cams)
                    ids += (ids.empty() ? "" : ", ") + c->id();
                return hal_errf(-ENODEV, err, n,
                             "no camera '%s'; libcamera sees %zu camera(s): %s, expected one of "
                             "these as camera_id", cfg.camera_id, cams.size(), ids.c_str());
            }
        } else {
            cam_ = cams.front();
        }
    }
    id_ = cam_->id();
    rc = cam_->acquire();
    if (rc)
        return hal_errf(rc < 0 ? rc : -EBUSY, err, n,
                     "camera '%s': cannot acquire it: %s (is another program using it?)",
                     id_.c_str(), std::strerror(rc < 0 ? -rc : EBUSY));
    acquired_ = true;

    const lc::ControlList &props = cam_->properties();
    if (auto sz = props.get(lc::properties::PixelArraySize)) {
        max_w_ = sz->width;
        max_h_ = sz->height;
    }
    if (auto model = props.get(lc::properties::Model))
        model_ = *model;
    cam_->requestCompleted.connect(this, &LcCamera::on_complete);
    connected_ = true;
    return configure(cfg.width, cfg.height, HAL_PIXFMT_MONO16, err, n);
}

std::string LcCamera::formats_offered(const lc::StreamFormats &sf) const
{
    std::string s;
    for (const lc::PixelFormat &pf : sf.pixelformats()) {
        s += (s.empty() ? "" : ", ") + pf.toString();
        lc::SizeRange r = sf.range(pf);
        s += " up to " + r.max.toString();
    }
    return s.empty() ? std::string("none") : s;
}

/* The format to ask for: the unpacked twin of the best raw format offered (lc_format.c). */
int LcCamera::choose_format(lc::StreamConfiguration &sc, std::string &asked, int &bayer,
                            char *err, size_t n)
{
    std::vector<std::string> names;
    for (const lc::PixelFormat &pf : sc.formats().pixelformats())
        names.push_back(g_test.luma_as_mono8 && pf == lc::formats::NV12 ? "R8" : pf.toString());
    std::vector<const char *> ptrs;
    for (const std::string &s : names)
        ptrs.push_back(s.c_str());
    char pick[32], why[320];
    bayer = 0;
    if (g_test.request_format) { /* test-only: that format, whatever is offered */
        asked = g_test.request_format;
    } else {
        if (lc_format_request(ptrs.data(), ptrs.size(), bit_depth_, pick, sizeof pick, &bayer,
                              why, sizeof why))
            return hal_errf(-ENOTSUP, err, n, "camera '%s' %s", id_.c_str(), why);
        asked = pick;
    }
    sc.pixelFormat = lc::PixelFormat::fromString(asked);
    if (g_test.luma_as_mono8 && asked == "R8" && !g_test.request_format)
        sc.pixelFormat = lc::formats::NV12;
    return 0;
}

/* validate() may change the Bayer order (a sensor mounted rotated: the HQ camera's overlay says
 * rotation = 180), the packing (a Pi 5 gives 16-bit for unpacked) and the stride: all taken from
 * what it returns. Only a changed size is refused, and a format this backend cannot read. */
int LcCamera::validate_and_configure(uint32_t w, uint32_t h, char *err, size_t n)
{
    const char *id = id_.c_str();
    config_ = cam_->generateConfiguration({lc::StreamRole::Raw});
    if (!config_ || config_->empty()) /* a mono camera may have no raw role */
        config_ = cam_->generateConfiguration({lc::StreamRole::StillCapture});
    if (!config_ || config_->empty())
        return hal_errf(-ENOTSUP, err, n, "camera '%s' offers no raw stream", id);
    lc::StreamConfiguration &sc = config_->at(0);
    std::string asked;
    int bayer = 0;
    int rc = choose_format(sc, asked, bayer, err, n);
    if (rc)
        return rc;
    const lc::Size want(w, h);
    sc.size = want;
    if (sc.bufferCount < 1)
        sc.bufferCount = 1;
    lc::CameraConfiguration::Status st = lc::CameraConfiguration::Invalid;
#if LC_HAS_SENSOR_CONFIG
    if (bayer) { /* pin the sensor mode, as rpicam-apps does; a pipeline that refuses: without */
        lc::SensorConfiguration sensor;
        sensor.bitDepth = bit_depth_;
        sensor.outputSize = want;
        config_->sensorConfig = sensor;
        st = config_->validate();
        if (st == lc::CameraConfiguration::Invalid) {
            config_->sensorConfig.reset();
            sc.pixelFormat = lc::PixelFormat::fromString(asked);
            sc.size = want;
        }
    }
#endif
    if (st == lc::CameraConfiguration::Invalid)
        st = config_->validate();
    if (st == lc::CameraConfiguration::Invalid)
        return hal_errf(-EINVAL, err, n, "camera '%s' refuses %ux%u %s as invalid; it offers: %s, "
                        "expected sensor_width_px and sensor_height_px of a sensor mode", id, w, h,
                        asked.c_str(), formats_offered(sc.formats()).c_str());
    if (sc.size != want)
        return hal_errf(-EINVAL, err, n, "camera '%s' cannot deliver %ux%u: validate() proposes "
                        "%s; it offers: %s, expected sensor_width_px and sensor_height_px of a "
                        "sensor mode", id, w, h, sc.toString().c_str(),
                        formats_offered(sc.formats()).c_str());
    std::string got = sc.pixelFormat.toString();
    if (g_test.luma_as_mono8 && sc.pixelFormat == lc::formats::NV12)
        got = "R8"; /* test-only: the luma plane as 8-bit mono */
    char why[384];
    rc = lc_format_layout(id, asked.c_str(), got.c_str(), bit_depth_, &layout_, why, sizeof why);
    if (rc)
        return hal_errf(rc, err, n, "%s", why);
    lc_format_info fi;
    cfa_ = lc_format_parse(got.c_str(), &fi) == 0 ? hal_cfa_from_order(fi.order) : uint32_t{HAL_CFA_NONE};
    rc = cam_->configure(config_.get());
    if (rc)
        return hal_errf(rc < 0 ? rc : -EIO, err, n, "camera '%s': configure %s failed: %s", id,
                     sc.toString().c_str(), std::strerror(rc < 0 ? -rc : EIO));
    stream_ = sc.stream();
    stride_ = sc.stride;
    size_t row = lc_row_bytes(&layout_, w);
    if (stride_ < row)
        return hal_errf(-EPROTO, err, n, "camera '%s': stride %u for %u samples of %s, expected at "
                     "least %zu bytes", id, stride_, w, got.c_str(), row);
    return 0;
}

/* The controls and their limits as the configured mode has them: before configure() a
 * Raspberry Pi reports a placeholder exposure range (1 to 66666 us). */
int LcCamera::read_controls(char *err, size_t n)
{
    const char *id = id_.c_str();
    const lc::ControlInfoMap &ci = cam_->controls();
    std::vector<const char *> names;
    for (const auto &c : ci)
        names.push_back(c.first->name().c_str());
    if (g_test.skip_exposure_control)
        names.push_back("ExposureTime");
    char why[320];
    int rc = lc_plan_controls(id, names.data(), names.size(), &plan_, why, sizeof why);
    if (rc)
        return hal_errf(rc, err, n, "%s", why);
    exposure_min_ = exposure_max_ = 0;
    auto exp = ci.find(lc::controls::ExposureTime.id());
    if (exp != ci.end()) {
        if (exp->second.min().type() == lc::ControlTypeInteger32)
            exposure_min_ = exp->second.min().get<int32_t>();
        if (exp->second.max().type() == lc::ControlTypeInteger32)
            exposure_max_ = exp->second.max().get<int32_t>();
    }
    gain_min_ = gain_max_ = 0.0;
    auto gain = ci.find(lc::controls::AnalogueGain.id());
    if (gain != ci.end()) {
        if (gain->second.min().type() == lc::ControlTypeFloat)
            gain_min_ = gain->second.min().get<float>();
        if (gain->second.max().type() == lc::ControlTypeFloat)
            gain_max_ = gain->second.max().get<float>();
    }
    rc = lc_check_exposures(id, board_exposures_.data(), board_exposures_.size(),
                            exposures_key_.c_str(), exposure_min_, exposure_max_, width_, height_,
                            why, sizeof why);
    if (!rc && plan_.gain)
        rc = lc_check_gain(id, board_gain_, gain_min_, gain_max_, why, sizeof why);
    if (!rc && !plan_.gain && board_gain_ != 1.0)
        rc = hal_errf(-ENOTSUP, why, sizeof why, "camera '%s' has no analogue gain control, "
                      "expected analogue_gain = 1", id);
    return rc ? hal_errf(rc, err, n, "%s", why) : 0;
}

int LcCamera::allocate(uint32_t h, char *err, size_t n)
{
    const char *id = id_.c_str();
    alloc_ = std::make_unique<lc::FrameBufferAllocator>(cam_);
    int rc = alloc_->allocate(stream_);
    if (rc <= 0)
        return hal_errf(rc < 0 ? rc : -ENOMEM, err, n, "camera '%s': cannot allocate buffers: %s "
                        "(libcamera needs a DMA heap, /dev/dma_heap/*, or /dev/udmabuf, which "
                        "the user can open)", id, std::strerror(rc < 0 ? -rc : ENOMEM));
    const auto &buffers = alloc_->buffers(stream_);
    size_t row = lc_row_bytes(&layout_, width_);
    size_t frame = (size_t)stride_ * (h - 1u) + row;
    for (size_t i = 0; i < buffers.size(); i++) {
        const auto &planes = buffers[i]->planes();
        if (planes.empty())
            return hal_errf(-ENOTSUP, err, n, "camera '%s': a raw buffer with no plane", id);
        const lc::FrameBuffer::Plane &p = planes[0];
        Mapping m;
        m.fd = p.fd.get();
        m.offset = p.offset == lc::FrameBuffer::Plane::kInvalidOffset ? 0 : p.offset;
        m.plane_len = p.length;
        m.map_len = m.offset + m.plane_len;
        if (m.plane_len < frame)
            return hal_errf(-EPROTO, err, n, "camera '%s': buffer of %zu bytes, a frame needs %zu",
                         id, m.plane_len, frame);
        void *a = mmap(nullptr, m.map_len, PROT_READ, MAP_SHARED, m.fd, 0);
        if (a == MAP_FAILED) {
            int e = errno;
            return hal_errf(-e, err, n, "camera '%s': cannot map buffer %zu: %s", id, i,
                         std::strerror(e));
        }
        m.addr = static_cast<uint8_t *>(a);
        maps_.push_back(m);
        std::unique_ptr<lc::Request> req = cam_->createRequest(i);
        if (!req)
            return hal_errf(-ENOMEM, err, n, "camera '%s': cannot create a request", id);
        rc = req->addBuffer(stream_, buffers[i].get());
        if (rc)
            return hal_errf(rc < 0 ? rc : -EIO, err, n, "camera '%s': cannot add buffer %zu: %s", id,
                         i, std::strerror(rc < 0 ? -rc : EIO));
        requests_.push_back(std::move(req));
    }
    done_.reserve(requests_.size());
    return 0;
}

int LcCamera::configure(uint32_t w, uint32_t h, hal_pixfmt f, char *err, size_t n)
{
    if (f != HAL_PIXFMT_MONO16)
        return hal_errf(-EINVAL, err, n, "camera '%s': pixel format %d asked, expected MONO16",
                        id_.c_str(), (int)f);
    if (configured_ && w == width_ && h == height_)
        return 0; /* buffers are allocated and mapped once */
    unconfigure();
    width_ = w;
    height_ = h;
    int rc = validate_and_configure(w, h, err, n);
    if (!rc)
        rc = read_controls(err, n);
    if (!rc)
        rc = allocate(h, err, n);
    if (rc)
        return rc;
    /* every key the list will hold, inserted now: later sets overwrite in place */
    start_controls_ = std::make_unique<lc::ControlList>(cam_->controls());
    fill_start_controls();
    configured_ = true;
    return 0;
}

/* Manual exposure and gain, auto white balance off (it adds start-up frames: with a
 * multi-second exposure the first capture would time out), a frame at least as long as the
 * exposure (the pipeline raises the minimum to the mode's). Overwriting a key already in the
 * list with a value of the same size allocates nothing. */
void LcCamera::fill_start_controls()
{
    lc::ControlList &list = *start_controls_;
    if (plan_.ae_enable)
        list.set(lc::controls::AeEnable, false);
#if LC_HAS_EXPOSURE_MODE
    if (plan_.exposure_mode)
        list.set(lc::controls::ExposureTimeMode, lc::controls::ExposureTimeModeManual);
    if (plan_.gain_mode)
        list.set(lc::controls::AnalogueGainMode, lc::controls::AnalogueGainModeManual);
#endif
    if (plan_.awb_enable)
        list.set(lc::controls::AwbEnable, false);
    list.set(lc::controls::ExposureTime, static_cast<int32_t>(exposure_us_));
    if (plan_.gain)
        list.set(lc::controls::AnalogueGain, static_cast<float>(gain_));
    if (plan_.frame_duration) {
        int64_t d = static_cast<int64_t>(exposure_us_) + 1000;
        list.set(lc::controls::FrameDurationLimits, {d, d + 200000});
    }
}

void LcCamera::unconfigure()
{
    requests_.clear();
    for (const Mapping &m : maps_)
        munmap(m.addr, m.map_len);
    maps_.clear();
    if (alloc_ && stream_)
        alloc_->free(stream_);
    alloc_.reset();
    config_.reset();
    start_controls_.reset();
    stream_ = nullptr;
    configured_ = false;
}

void LcCamera::shutdown()
{
    unconfigure();
    if (cam_) {
        if (connected_)
            cam_->requestCompleted.disconnect(this, &LcCamera::on_complete);
        if (acquired_)
            cam_->release();
        cam_.reset(); /* every Camera goes before its manager */
    }
    connected_ = acquired_ = false;
    cm_.reset();
}

int LcCamera::get_info(hal_camera_info *info) const
{
    std::memset(info, 0, sizeof *info);
    std::snprintf(info->name, sizeof info->name, "%s", model_.empty() ? id_.c_str() : model_.c_str());
    info->max_width = max_w_;
    info->max_height = max_h_;
    info->bit_depth = bit_depth_;
    return 0;
}

int LcCamera::set_exposure(uint32_t us)
{
    g_last_error[0] = '\0';
    if (us < 1 || us > static_cast<uint32_t>(INT32_MAX))
        return -EINVAL;
    char why[320];
    int rc = lc_check_exposures(id_.c_str(), &us, 1, "exposure", exposure_min_, exposure_max_,
                                width_, height_, why, sizeof why);
    if (rc)
        return why_text(rc, why);
    exposure_us_ = us;
    if (start_controls_)
        fill_start_controls();
    return 0;
}

int LcCamera::set_gain(double g)
{
    g_last_error[0] = '\0';
    if (!(g >= PC_ANALOGUE_GAIN_MIN && g <= PC_ANALOGUE_GAIN_MAX))
        return -EINVAL;
    if (!plan_.gain && g != 1.0)
        return why(-ENOTSUP, "libcamera: camera '%s' has no analogue gain control, expected "
                   "analogue_gain = 1", id_.c_str());
    char text[320];
    int rc = plan_.gain ? lc_check_gain(id_.c_str(), g, gain_min_, gain_max_, text, sizeof text) : 0;
    if (rc)
        return why_text(rc, text);
    gain_ = g;
    if (start_controls_)
        fill_start_controls();
    return 0;
}

void LcCamera::on_complete(lc::Request *r)
{
    /* libcamera's thread; the capture thread does the rest */
    {
        std::lock_guard<std::mutex> lk(mu_);
        if (done_.size() < done_.capacity())
            done_.push_back(r);
    }
    cv_.notify_one();
}

bool LcCamera::frame_matches(const lc::ControlList &md) const
{
    /* the sensor rounds exposure to whole lines: 2 % or 50 us */
    if (auto e = md.get(lc::controls::ExposureTime))
        if (!near(*e, exposure_us_, 0.02, 50.0))
            return false;
    if (auto g = md.get(lc::controls::AnalogueGain))
        if (!near(*g, gain_, 0.02, 0.01))
            return false;
    return true;
}

int LcCamera::copy_out(lc::Request *r, const lc::FrameBuffer *fb, void *buf, size_t bytes,
                       hal_frame_info *info)
{
    const Mapping &m = maps_.at(r->cookie());
    auto used = fb->metadata().planes();
    size_t n = used.size() ? std::min<size_t>(used[0].bytesused, m.plane_len) : m.plane_len;
    if (n == 0)
        n = m.plane_len;
    dmabuf_sync(m.fd, DMA_BUF_SYNC_START);
    int rc = lc_unpack_frame(&layout_, m.addr + m.offset, n, stride_, width_, height_,
                             static_cast<uint16_t *>(buf), bytes / sizeof(uint16_t), width_);
    dmabuf_sync(m.fd, DMA_BUF_SYNC_END);
    if (rc)
        return why(rc == -ENOSPC ? -EPROTO : rc, /* the frame came shorter than configured */
                   "libcamera: a frame of %zu bytes, stride %u, is too short for %ux%u samples", n,
                   stride_, width_, height_);
    if (info) {
        const lc::ControlList &md = r->metadata();
        std::memset(info, 0, sizeof *info);
        info->timestamp_ns = fb->metadata().timestamp;
        info->sequence = fb->metadata().sequence;
        info->width = width_;
        info->height = height_;
        info->stride = width_;
        info->format = HAL_PIXFMT_MONO16;
        auto e = md.get(lc::controls::ExposureTime);
        info->exposure_us = e && *e > 0 ? static_cast<uint32_t>(*e) : exposure_us_;
        auto g = md.get(lc::controls::AnalogueGain);
        info->analogue_gain = g ? *g : gain_;
        info->saturation_dn = std::ldexp(1.0, static_cast<int>(layout_.bits)) - 1.0;
        /* the order of the raw format validate() returned: a sensor mounted rotated 180 degrees
         * (the HQ camera's overlay) turns RGGB into BGGR, and the format says so */
        info->cfa = cfa_;
        /* libcamera states black levels on a 16-bit scale */
        if (auto bl = md.get(lc::controls::SensorBlackLevels)) {
            double s = 0.0;
            for (int32_t v : *bl)
                s += v;
            info->black_level_dn = s / 4.0 / std::ldexp(1.0, 16 - static_cast<int>(layout_.bits));
        }
    }
    return 0;
}

int LcCamera::capture(void *buf, size_t bytes, uint32_t timeout_ms, hal_frame_info *info)
{
    g_last_error[0] = '\0';
    if (!configured_ || !buf)
        return why(-EINVAL, "libcamera: capture before configure, or no buffer");
    if (bytes < static_cast<size_t>(width_) * height_ * sizeof(uint16_t))
        return why(-ENOSPC, "libcamera: a buffer of %zu bytes for %ux%u 16-bit samples", bytes,
                   width_, height_);
    {
        std::lock_guard<std::mutex> lk(mu_);
        done_.clear();
    }
    /* started per capture, with our controls: no frame began before this call */
    int rc = cam_->start(start_controls_.get());
    if (rc)
        return why(rc < 0 ? rc : -EIO, "libcamera: camera '%s' did not start: %s", id_.c_str(),
                   std::strerror(rc < 0 ? -rc : EIO));
    for (auto &req : requests_) {
        req->reuse(lc::Request::ReuseBuffers); /* no controls: the start list holds them */
        rc = cam_->queueRequest(req.get());
        if (rc) {
            cam_->stop();
            return why(rc < 0 ? rc : -EIO, "libcamera: camera '%s': cannot queue a request: %s",
                       id_.c_str(), std::strerror(rc < 0 ? -rc : EIO));
        }
    }
    const uint32_t wait_ms = timeout_ms ? timeout_ms : kDefaultTimeoutMs;
    auto deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(wait_ms);
    int result = -ETIMEDOUT, wrong = 0, failed = 0;
    int32_t last_exposure = -1;
    float last_gain = -1.0f;
    std::unique_lock<std::mutex> lk(mu_);
    for (;;) {
        if (!cv_.wait_until(lk, deadline, [this] { return !done_.empty(); }))
            break;
        lc::Request *r = done_.front();
        done_.erase(done_.begin());
        lk.unlock();
        const lc::FrameBuffer *fb = r->findBuffer(stream_);
        bool ok = r->status() == lc::Request::RequestComplete && fb &&
                  fb->metadata().status == lc::FrameMetadata::FrameSuccess;
        if (ok && frame_matches(r->metadata())) {
            result = copy_out(r, fb, buf, bytes, info);
            lk.lock();
            break;
        }
        if (!ok)
            failed++;
        if (ok) {
            if (auto e = r->metadata().get(lc::controls::ExposureTime))
                last_exposure = *e;
            if (auto g = r->metadata().get(lc::controls::AnalogueGain))
                last_gain = *g;
        }
        if (ok && ++wrong >= kMaxWrongFrames) {
            /* frames come, never at the exposure and gain asked */
            result = why(-ERANGE, "libcamera: %d frames came, none at exposure %u us and gain "
                         "%.3g; the last reported %d us and gain %.3g", wrong, exposure_us_,
                         gain_, static_cast<int>(last_exposure), static_cast<double>(last_gain));
            lk.lock();
            break;
        }
        r->reuse(lc::Request::ReuseBuffers);
        rc = cam_->queueRequest(r);
        lk.lock();
        if (rc) {
            result = why(rc < 0 ? rc : -EIO, "libcamera: camera '%s': cannot queue a request "
                         "again: %s", id_.c_str(), std::strerror(rc < 0 ? -rc : EIO));
            break;
        }
    }
    if (result == -ETIMEDOUT)
        why(result, "libcamera: no frame at exposure %u us within %u ms (%d at another exposure "
            "or gain, %d failed), expected capture_timeout_ms well above the exposure",
            exposure_us_, wait_ms, wrong, failed);
    lk.unlock();
    cam_->stop(); /* completes what is queued, as cancelled, on libcamera's thread */
    lk.lock();
    done_.clear();
    return result;
}

/* ---- the C side ---- */
std::mutex g_slot_mu;
bool g_slot_taken = false; /* a CameraManager exists (or a test holds the slot) */
char g_name[128] = "libcamera";

LcCamera *dev_of(const hal_camera *cam) { return cam ? static_cast<LcCamera *>(cam->data) : nullptr; }

void free_slot()
{
    std::lock_guard<std::mutex> lk(g_slot_mu);
    g_slot_taken = false;
}

int lc_get_info(const hal_camera *cam, hal_camera_info *info)
{
    LcCamera *d = dev_of(cam);
    return d && info ? d->get_info(info) : -EINVAL;
}

int lc_configure(const hal_camera *cam, uint32_t w, uint32_t h, hal_pixfmt f)
{
    LcCamera *d = dev_of(cam);
    if (!d)
        return -EINVAL;
    try {
        return d->configure(w, h, f, nullptr, 0);
    } catch (...) {
        return -ENOMEM;
    }
}

int lc_set_exposure(const hal_camera *cam, uint32_t us)
{
    LcCamera *d = dev_of(cam);
    return d ? d->set_exposure(us) : -EINVAL;
}

int lc_set_gain(const hal_camera *cam, double g)
{
    LcCamera *d = dev_of(cam);
    return d ? d->set_gain(g) : -EINVAL;
}

int lc_capture(const hal_camera *cam, void *buf, size_t bytes, uint32_t timeout_ms,
                          hal_frame_info *info)
{
    LcCamera *d = dev_of(cam);
    if (!d)
        return -EINVAL;
    try {
        return d->capture(buf, bytes, timeout_ms, info);
    } catch (...) {
        return -EIO;
    }
}

void lc_close(const hal_camera *cam)
{
    LcCamera *d = dev_of(cam);
    if (!d)
        return;
    try {
        delete d;
    } catch (...) {
    }
    /* cam is const to the HAL; data is ours to clear */
    const_cast<hal_camera *>(cam)->data = nullptr;
    free_slot();
}

const hal_camera_api kApi = {
    lc_get_info, lc_configure, lc_set_exposure, lc_set_gain, lc_capture, lc_close,
};

} /* namespace */

extern "C" int hal_libcamera_camera_init(struct hal_camera *cam,
                                         const struct hal_libcamera_config *cfg, char *err,
                                         size_t err_len)
{
    if (!cam || !cfg)
        return -EINVAL;
    g_last_error[0] = '\0';
    {
        std::lock_guard<std::mutex> lk(g_slot_mu);
        if (g_slot_taken)
            return hal_errf(-EBUSY, err, err_len,
                         "libcamera: a camera is already open in this process, expected it "
                         "closed first (libcamera allows one CameraManager per process)");
        g_slot_taken = true;
    }
    try {
        auto d = std::make_unique<LcCamera>();
        int rc = d->open(*cfg, err, err_len);
        if (rc) {
            d.reset(); /* releases camera and manager before the slot */
            free_slot();
            return rc;
        }
        std::snprintf(g_name, sizeof g_name, "%s", d->id().c_str());
        cam->name = g_name;
        cam->api = &kApi;
        cam->data = d.release();
        return 0;
    } catch (const std::bad_alloc &) {
        free_slot();
        return hal_errf(-ENOMEM, err, err_len, "libcamera: out of memory while opening the camera");
    } catch (...) {
        free_slot();
        return hal_errf(-EIO, err, err_len, "libcamera: unexpected exception while opening the camera");
    }
}

extern "C" const char *hal_libcamera_last_error(const struct hal_camera *cam)
{
    (void)cam;
    return g_last_error;
}

extern "C" void hal_libcamera_test_set_options(const struct hal_libcamera_test_options *o)
{
    g_test = o ? *o : hal_libcamera_test_options{nullptr, 0, 0};
}

extern "C" void hal_libcamera_test_hold_manager(int hold)
{
    std::lock_guard<std::mutex> lk(g_slot_mu);
    g_slot_taken = hold != 0;
}
