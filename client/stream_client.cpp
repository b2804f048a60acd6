#include "client/stream_client.h"

#include <boost/asio/connect.hpp>
#include <boost/asio/write.hpp>

#include <algorithm>

#include "common/error.h"
#include "common/wavelet_filters.h"

namespace fwvr {

namespace asio = boost::asio;
using tcp = asio::ip::tcp;

namespace {

double ms_since(StreamClient::Clock::time_point t) {
  return std::chrono::duration<double, std::milli>(StreamClient::Clock::now() - t).count();
}

void set_vec(v1::Vec3* out, const Vec3& v) {
  out->set_x(v.x);
  out->set_y(v.y);
  out->set_z(v.z);
}

ProtocolError error_from(const v1::ErrorReply& e) {
  return ProtocolError(e.code(), "server: " + v1::ErrorCode_Name(e.code()) + ": " + e.message(), e.fatal(),
                       e.request_id());
}

}  // namespace

StreamClient::StreamClient(StreamClientOptions options)
    : options_(std::move(options)), socket_(io_), decoder_(options_.max_frame_bytes), read_buffer_(64 * 1024) {}

StreamClient::~StreamClient() { close(); }

bool StreamClient::connected() const { return socket_.is_open(); }

void StreamClient::close() {
  boost::system::error_code ec;
  if (socket_.is_open()) {
    socket_.shutdown(tcp::socket::shutdown_both, ec);
    socket_.close(ec);
  }
}

void StreamClient::run_for(std::chrono::milliseconds timeout, const bool& done) {
  io_.restart();
  io_.run_for(timeout);
  if (!done) {
    // Timed out: cancel the operation and let its handler run.
    boost::system::error_code ec;
    socket_.cancel(ec);
    io_.restart();
    io_.run();
  }
}

void StreamClient::connect(bool send_hello) {
  tcp::resolver resolver(io_);
  boost::system::error_code ec;
  const auto endpoints = resolver.resolve(options_.host, std::to_string(options_.port), ec);
  require(!ec, "cannot resolve " + options_.host + ": " + ec.message());
  bool done = false;
  boost::system::error_code connect_ec = asio::error::would_block;
  socket_.close(ec);
  socket_.open(endpoints.begin()->endpoint().protocol(), ec);
  require(!ec, "socket: " + ec.message());
  if (options_.receive_buffer > 0) {
    socket_.set_option(asio::socket_base::receive_buffer_size(options_.receive_buffer), ec);
  }
  socket_.async_connect(endpoints.begin()->endpoint(), [&](const boost::system::error_code& e) {
    connect_ec = e;
    done = true;
  });
  run_for(options_.timeout, done);
  require(done && !connect_ec, "cannot connect to " + options_.host + ":" + std::to_string(options_.port) + ": " +
                                   (done ? connect_ec.message() : std::string("timeout")));
  socket_.set_option(tcp::no_delay(true), ec);
  if (!send_hello) return;

  v1::ClientMessage hello;
  auto* h = hello.mutable_hello();
  h->set_max_version(options_.max_version);
  h->set_min_version(options_.min_version);
  h->set_viewport_width(static_cast<uint32_t>(std::max(0, options_.viewport_width)));
  h->set_viewport_height(static_cast<uint32_t>(std::max(0, options_.viewport_height)));
  h->set_token(options_.token);
  h->set_client_name(options_.client_name);
  send(hello);
  server_hello_ = expect(v1::ServerMessage::kHello, "hello").hello();
}

void StreamClient::send_raw(const std::string& bytes) {
  boost::system::error_code ec;
  asio::write(socket_, asio::buffer(bytes), ec);
  if (ec) throw Error("send failed: " + ec.message());
}

void StreamClient::send(const v1::ClientMessage& message) { send_raw(encode_frame(message, kMaxClientFrameBytes)); }

std::optional<v1::ServerMessage> StreamClient::read_message(std::chrono::milliseconds timeout, size_t* frame_bytes) {
  v1::ServerMessage message;
  const auto deadline = Clock::now() + timeout;
  for (;;) {
    size_t bytes = 0;
    if (decoder_.next(message, &bytes)) {
      bytes_total_ += bytes;
      if (frame_bytes) *frame_bytes = bytes;
      return message;
    }
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now());
    if (left.count() <= 0) return std::nullopt;
    require(socket_.is_open(), "connection closed");
    bool done = false;
    boost::system::error_code read_ec;
    size_t got = 0;
    socket_.async_read_some(asio::buffer(read_buffer_), [&](const boost::system::error_code& e, size_t n) {
      read_ec = e;
      got = n;
      done = true;
    });
    run_for(left, done);
    if (got) decoder_.feed(read_buffer_.data(), got);
    if (read_ec == asio::error::operation_aborted) continue;  // timeout: loop ends on the deadline
    if (read_ec) {
      close();
      if (read_ec == asio::error::eof) {
        throw Error(decoder_.mid_frame() ? "connection closed in the middle of a frame" : "connection closed by the server");
      }
      throw Error("receive failed: " + read_ec.message());
    }
  }
}

v1::ServerMessage StreamClient::expect(v1::ServerMessage::BodyCase body, const char* what) {
  const auto deadline = Clock::now() + options_.timeout;
  for (;;) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now());
    require(left.count() > 0, std::string("timeout waiting for ") + what);
    auto m = poll(left);
    if (!m) continue;
    if (m->body_case() == body) return *m;
    if (m->has_error()) throw error_from(m->error());
    // Anything else (late bands of an earlier view) was handled by poll().
  }
}

std::vector<v1::DatasetSummary> StreamClient::list_datasets() {
  v1::ClientMessage m;
  m.mutable_list_datasets();
  send(m);
  const auto reply = expect(v1::ServerMessage::kDatasetList, "dataset list");
  return {reply.dataset_list().datasets().begin(), reply.dataset_list().datasets().end()};
}

v1::DatasetInfo StreamClient::open_dataset(const std::string& name) {
  v1::ClientMessage m;
  m.mutable_open_dataset()->set_name(name);
  send(m);
  return expect(v1::ServerMessage::kDatasetInfo, "dataset info").dataset_info();
}

v1::ViewRequest make_view_request(const ViewParams& p, uint64_t request_id) {
  v1::ViewRequest r;
  r.set_request_id(request_id);
  set_vec(r.mutable_direction(), p.direction);
  set_vec(r.mutable_up(), p.up);
  r.set_size(static_cast<uint32_t>(std::max(0, p.size)));
  r.set_pixel_size(p.pixel);
  r.set_fit(p.fit);
  r.set_levels(static_cast<uint32_t>(std::max(0, p.levels)));
  r.set_wavelet(p.wavelet);
  r.set_kernel(p.kernel);
  r.set_finest_level(static_cast<uint32_t>(std::max(0, p.finest_level)));
  r.set_interacting(p.interacting);
  r.set_viewport_width(static_cast<uint32_t>(std::max(0, p.viewport_width)));
  r.set_viewport_height(static_cast<uint32_t>(std::max(0, p.viewport_height)));
  return r;
}

uint64_t StreamClient::request_view(const ViewParams& p) {
  v1::ClientMessage m;
  const uint64_t id = next_id_++;
  *m.mutable_view_request() = make_view_request(p, id);
  send(m);
  current_id_ = id;
  sent_at_ = Clock::now();
  view_bytes_ = 0;
  have_header_ = false;
  have_image_ = false;
  progressive_ = nullptr;
  bands_received_ = 0;
  assembler_.clear();  // a partial band of the superseded view is abandoned
  return id;
}

void StreamClient::cancel(uint64_t request_id) {
  v1::ClientMessage m;
  m.mutable_cancel()->set_request_id(request_id);
  send(m);
}

void StreamClient::handle_header(const v1::ViewHeader& h) {
  require(h.size() >= 2 && h.size() % 2 == 0 && h.size() <= 65536 && h.levels() <= 30 &&
              (h.size() >> h.levels()) >= 2 && h.bands_size() >= 1 && h.bands_size() <= 1 + 3 * 30,
          "bad view header from the server");
  require(h.quantisation() == v1::QUANTISATION_INT16_LE, "unknown quantisation format in view header");
  header_ = h;
  have_header_ = true;
  band_seen_.assign(h.bands_size(), false);
  assembler_.reset(h);
  stage_ = -1;
  stage_work_ms_ = 0;
  const int J = static_cast<int>(h.levels());
  require(J >= 1, "view header with J = 0");
  {
    const Wavelet w = parse_wavelet(h.wavelet());
    const auto key = std::make_tuple(static_cast<int>(w), static_cast<int>(h.size()), J);
    auto& slot = images_[key];
    if (!slot) slot = std::make_unique<ProgressiveImage>(make_filter_bank(w, static_cast<int>(h.size())), J, options_.effort);
    slot->reset();
    progressive_ = slot.get();
  }
}

void StreamClient::handle_chunk(const v1::Band& chunk, const std::function<void(const StageEvent&)>& on_stage) {
  std::optional<QuantisedBand> band;
  try {
    if (!have_header_) throw ProtocolError(v1::ERROR_BAD_FRAME, "band before its view header", true, chunk.request_id());
    band = assembler_.add(chunk);
  } catch (const ProtocolError&) {
    close();  // the stream no longer matches the header: nothing after this can be trusted
    throw;
  }
  if (band) handle_band(*band, chunk.index(), on_stage);
}

void StreamClient::handle_band(const QuantisedBand& band, uint32_t index,
                               const std::function<void(const StageEvent&)>& on_stage) {
  // The assembler checked the slot (index, level, kind, size) against the header.
  require(index < band_seen_.size() && !band_seen_[index], "band index " + std::to_string(index) + " unknown or repeated");
  band_seen_[index] = true;
  ++bands_received_;
  const double received_ms = ms_since(sent_at_);

  const auto t0 = Clock::now();
  int stage = 0;
  double c2r_ms = 0;
  progressive_->add(band);
  stage = progressive_->stage();
  stage_work_ms_ += ms_since(t0);
  if (stage <= stage_) return;  // the level is not complete yet
  const auto t1 = Clock::now();
  image_ = progressive_->image();
  c2r_ms = ms_since(t1);
  have_image_ = true;
  stage_ = stage;
  StageEvent e;
  e.request_id = current_id_;
  e.stage = stage;
  e.level = static_cast<int>(header_.levels()) + 1 - stage;
  e.bytes_received = view_bytes_;
  e.ms_since_request = received_ms;
  e.reconstruction_ms = stage_work_ms_ + c2r_ms;
  e.c2r_ms = c2r_ms;
  e.last = bands_received_ == static_cast<size_t>(header_.bands_size());
  e.image = &image_;
  stage_work_ms_ = 0;
  if (on_stage) on_stage(e);
}

std::optional<v1::ServerMessage> StreamClient::poll(std::chrono::milliseconds timeout,
                                                    const std::function<void(const StageEvent&)>& on_stage) {
  size_t frame_bytes = 0;
  auto m = read_message(timeout, &frame_bytes);
  if (!m) return m;
  switch (m->body_case()) {
    case v1::ServerMessage::kViewHeader:
      if (m->view_header().request_id() == current_id_) {
        view_bytes_ += frame_bytes;
        handle_header(m->view_header());
      }
      break;
    case v1::ServerMessage::kBand:
      if (m->band().request_id() == current_id_) {
        view_bytes_ += frame_bytes;
        handle_chunk(m->band(), on_stage);
      }
      break;
    case v1::ServerMessage::kViewDone:
      if (m->view_done().request_id() == current_id_) {
        view_bytes_ += frame_bytes;
        // A cancel purges the rest of a band in progress; otherwise every
        // band that began must have ended.
        if (assembler_.partial() && !m->view_done().cancelled()) {
          const std::string what = "view done while band " + std::to_string(assembler_.partial_index()) +
                                   " has only " + std::to_string(assembler_.partial_bytes()) +
                                   " bytes: chunks missing";
          close();
          throw ProtocolError(v1::ERROR_BAD_FRAME, what, true, current_id_);
        }
        assembler_.clear();
      }
      break;
    case v1::ServerMessage::kError:
      if (m->error().fatal()) close();
      break;
    case v1::ServerMessage::BODY_NOT_SET:
      close();
      throw ProtocolError(v1::ERROR_BAD_FRAME, "server message without a body", true);
    default:
      break;
  }
  return m;
}

ViewSummary StreamClient::receive_view(uint64_t id, const std::function<void(const StageEvent&)>& on_stage) {
  require(id == current_id_, "receive_view: request " + std::to_string(id) + " is not the current view");
  ViewSummary summary;
  summary.request_id = id;
  const auto record = [&](const StageEvent& e) {
    StageEvent copy = e;
    copy.image = nullptr;
    summary.stages.push_back(copy);
    if (on_stage) on_stage(e);
  };
  for (;;) {
    auto m = poll(options_.timeout, record);
    require(m.has_value(), "timeout waiting for view " + std::to_string(id));
    if (m->has_error() && (m->error().fatal() || m->error().request_id() == id)) throw error_from(m->error());
    if (m->has_view_header() && m->view_header().request_id() == id) summary.header = m->view_header();
    if (m->has_view_done() && m->view_done().request_id() == id) {
      summary.done = m->view_done();
      break;
    }
  }
  summary.bytes_received = view_bytes_;
  summary.ms_total = ms_since(sent_at_);
  if (have_image_) summary.final_image = image_;
  return summary;
}

ViewSummary StreamClient::render(const ViewParams& params, const std::function<void(const StageEvent&)>& on_stage) {
  return receive_view(request_view(params), on_stage);
}

}  // namespace fwvr
