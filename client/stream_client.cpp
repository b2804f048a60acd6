#include "client/stream_client.h"

#include <boost/asio/connect.hpp>
#include <boost/asio/write.hpp>

#include <algorithm>
#include <limits>

#include "common/coding/coded_layout.h"
#include "common/error.h"
#include "common/timing.h"
#include "common/wavelet_filters.h"

namespace fwvr {

namespace asio = boost::asio;
using tcp = asio::ip::tcp;

namespace {

// Payload budget of a pipelined request before the link rate is measured.
constexpr double kBootstrapBudget = 2400;

ProtocolError error_from(const v1::ErrorReply& e) {
  return ProtocolError(e.code(), "server: " + v1::ErrorCode_Name(e.code()) + ": " + e.message(), e.fatal(),
                       e.request_id());
}

}  // namespace

StreamClient::StreamClient(StreamClientOptions options)
    : options_(std::move(options)),
      tls_context_(options_.tls.enabled ? make_client_tls_context(options_.tls.ca_file) : nullptr),
      transport_(io_.get_executor()),
      decoder_(options_.max_frame_bytes),
      read_buffer_(64 * 1024) {}

StreamClient::~StreamClient() { close(); }

bool StreamClient::connected() const { return transport_.socket().is_open(); }

void StreamClient::close() {
  boost::system::error_code ec;
  tcp::socket& socket = transport_.socket();
  if (socket.is_open()) {
    socket.shutdown(tcp::socket::shutdown_both, ec);
    socket.close(ec);
  }
}

void StreamClient::run_for(std::chrono::milliseconds timeout, const bool& done) {
  io_.restart();
  io_.run_for(timeout);
  if (!done) {
    // Timed out: cancel the operation and let its handler run.
    boost::system::error_code ec;
    transport_.socket().cancel(ec);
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
  close();
  tcp::socket socket(io_);
  socket.open(endpoints.begin()->endpoint().protocol(), ec);
  require(!ec, "socket: " + ec.message());
  if (options_.receive_buffer > 0) {
    socket.set_option(asio::socket_base::receive_buffer_size(options_.receive_buffer), ec);
  }
  transport_ = Transport(std::move(socket));
  received_any_ = false;
  decoder_ = FrameDecoder(options_.max_frame_bytes);
  const std::string where = options_.host + ":" + std::to_string(options_.port);
  transport_.socket().async_connect(endpoints.begin()->endpoint(), [&](const boost::system::error_code& e) {
    connect_ec = e;
    done = true;
  });
  run_for(options_.timeout, done);
  require(done && !connect_ec, "cannot connect to " + where + ": " + (done ? connect_ec.message() : std::string("timeout")));
  transport_.socket().set_option(tcp::no_delay(true), ec);
  if (tls_context_) {
    transport_ = Transport(std::move(transport_.socket()), *tls_context_);
    transport_.expect_server_name(options_.tls.server_name.empty() ? options_.host : options_.tls.server_name);
    done = false;
    boost::system::error_code handshake_ec = asio::error::would_block;
    transport_.async_handshake(asio::ssl::stream_base::client, [&](const boost::system::error_code& e) {
      handshake_ec = e;
      done = true;
    });
    run_for(options_.timeout, done);
    if (!done || handshake_ec) {
      const long verify = SSL_get_verify_result(transport_.ssl_stream()->native_handle());
      const std::string why = done ? describe_tls_failure(handshake_ec, transport_.ssl_stream()->native_handle())
                                   : std::string("timeout");
      close();
      const std::string message = "TLS handshake with " + where + " failed: " + why;
      if (done && verify != X509_V_OK) throw TlsVerifyError(message);
      throw Error(message);
    }
  }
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
  asio::write(transport_, asio::buffer(bytes), ec);
  if (ec) throw Error("send failed: " + ec.message());
}

void StreamClient::send(const v1::ClientMessage& message) { send_raw(encode_frame(message, kMaxClientFrameBytes)); }

std::optional<v1::ServerMessage> StreamClient::read_message(std::chrono::milliseconds timeout, size_t* frame_bytes) {
  v1::ServerMessage message;
  const auto deadline = Clock::now() + timeout;
  for (;;) {
    size_t bytes = 0;
    if (decoder_.next(message, &bytes)) {
      if (frame_bytes) *frame_bytes = bytes;
      return message;
    }
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now());
    if (left.count() <= 0) return std::nullopt;
    require(transport_.socket().is_open(), "connection closed");
    bool done = false;
    boost::system::error_code read_ec;
    size_t got = 0;
    transport_.async_read_some(asio::buffer(read_buffer_), [&](const boost::system::error_code& e, size_t n) {
      read_ec = e;
      got = n;
      done = true;
    });
    run_for(left, done);
    if (got && !received_any_ && !transport_.tls() && got >= 2 && (read_buffer_[0] == 0x15 || read_buffer_[0] == 0x16) &&
        read_buffer_[1] == 0x03) {
      // A TLS record (alert 0x15 or handshake 0x16, version 3.x): no fwvr
      // frame starts so (its body would begin with tag byte 0x03, field 0).
      close();
      throw Error("the server at " + options_.host + ":" + std::to_string(options_.port) +
                  " answered with TLS: connect with --tls");
    }
    if (got) received_any_ = true;
    if (got) decoder_.feed(read_buffer_.data(), got);
    if (read_ec == asio::error::operation_aborted) continue;  // timeout: loop ends on the deadline
    if (read_ec) {
      close();
      if (tls_peer_closed(read_ec)) {
        throw Error(decoder_.mid_frame() ? "connection closed in the middle of a frame"
                    : received_any_     ? "connection closed by the server"
                                        : "connection closed by the server without a reply (a TLS port? then --tls)");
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
  to_wire(p.direction, r.mutable_direction());
  to_wire(p.up, r.mutable_up());
  r.set_size(static_cast<uint32_t>(std::max(0, p.size)));
  r.set_pixel_size(p.pixel);
  r.set_fit(p.fit);
  int levels = std::max(0, p.levels);
  if (p.levels_at_most && p.size >= 2 && p.size % 2 == 0) levels = std::min(levels, std::max(1, max_levels(p.wavelet, p.size)));
  r.set_levels(static_cast<uint32_t>(levels));
  r.set_levels_at_most(p.levels_at_most);
  r.set_wavelet(wavelet_name(p.wavelet));
  r.set_kernel(p.kernel);
  r.set_tolerance(p.tolerance);
  r.set_finest_level(static_cast<uint32_t>(std::max(0, p.finest_level)));
  r.set_interacting(p.interacting);
  r.set_viewport_width(static_cast<uint32_t>(std::max(0, p.viewport_width)));
  r.set_viewport_height(static_cast<uint32_t>(std::max(0, p.viewport_height)));
  if (p.coding == "raw") {
    r.set_coding(v1::CODING_RAW);
  } else if (p.coding == "embedded") {
    r.set_coding(v1::CODING_EMBEDDED);
  } else {
    require(p.coding.empty(), "coding must be raw, embedded or empty (the server's default), not '" + p.coding + "'");
  }
  r.set_byte_budget(p.byte_budget);
  r.set_target_psnr_db(p.target_psnr_db);
  return r;
}

uint64_t StreamClient::request_view(const ViewParams& p) {
  v1::ClientMessage m;
  const uint64_t id = next_id_++;
  v1::ViewRequest& r = *m.mutable_view_request();
  r = make_view_request(p, id);
  if (p.interacting && p.frame_interval_ms > 0) {
    r.set_frame_interval_ms(p.frame_interval_ms);
    r.set_link_bytes_per_second(rate_bps_);
    r.set_round_trip_ms(rtt_ms_);
    // Pipelined, the round trip overlaps the previous view's bytes, so a
    // picture may take the whole interval F on the line at rate R. Its frames
    // are the header and ViewDone (W bytes) and packets of <= 600 payload
    // bytes with w bytes of frame each, so a payload budget B costs about
    // W + B (1 + w / 600):
    //   B = (R F / 1000 - W) / (1 + w / 600), at least 256 bytes,
    // W and w measured on the last coded view.
    // Before R is measured: kBootstrapBudget, a view longer than a token
    // bucket's burst (tc tbf, server/link_shaper.h: 1500 bytes), so that its
    // packets' arrival times show the rate (a smaller view after an idle
    // line arrives in one burst and measures nothing).
    if (p.pipelined && p.byte_budget == 0) {
      const double bytes =
          rate_bps_ > 0
              ? (rate_bps_ * p.frame_interval_ms / 1000 - view_overhead_bytes_) / (1 + packet_overhead_bytes_ / 600)
              : kBootstrapBudget;
      r.set_byte_budget(static_cast<uint64_t>(std::clamp(bytes, 256.0, 1e12)));
    }
  }
  // Pipelining: the view in flight is interacting and not complete, so the
  // server is asked to keep its frames and the client goes on with it until
  // the new view's first frame. One request ahead at most: behind a pending
  // one, a request supersedes as usual.
  const bool queue_behind = p.pipelined && p.interacting && !pending_view_ && current_id_ != 0 &&
                            view_id_ == current_id_ && !view_complete_ && view_interacting_;
  if (p.pipelined && p.interacting) r.set_after_current(true);
  // An interacting picture's header without what the client derives (band
  // list, frame) or does not need (coder, dataset): ~225 bytes less per
  // picture; settled ones too when the options say so.
  if (p.interacting || options_.compact_headers) r.set_compact_header(true);
  // JPIP-like cache model: the stream the client holds, whatever the view;
  // the server resumes only when the new view has the same key.
  if (p.resume && band_decoder_ && decoder_key_ != 0 && band_decoder_->bytes_held() > 0) {
    r.mutable_cache()->set_stream_key(decoder_key_);
    r.mutable_cache()->set_held_bytes(band_decoder_->bytes_held());
  }
  send(m);
  current_id_ = id;
  requested_interacting_ = p.interacting;
  if (queue_behind) {
    pending_view_ = true;
    pending_sent_at_ = Clock::now();
    return id;
  }
  pending_view_ = false;
  sent_at_ = Clock::now();
  begin_view();
  return id;
}

void StreamClient::begin_view() {
  if (pending_view_) {
    sent_at_ = pending_sent_at_;
    rtt_sample_clean_ = false;
  } else {
    rtt_sample_clean_ = true;
  }
  pending_view_ = false;
  previous_frame_at_ = last_frame_at_;
  view_id_ = current_id_;
  view_interacting_ = requested_interacting_;
  view_complete_ = false;
  view_bytes_ = 0;
  view_payload_ = 0;
  view_packet_frames_ = 0;
  view_header_frame_ = 0;
  have_header_ = false;
  header_.Clear();
  have_image_ = false;
  progressive_ = nullptr;
  bands_received_ = 0;
  assembler_.clear();  // a partial band of the superseded view is abandoned
  coded_ = false;
  stream_open_ = false;
  view_failed_ = false;
  refresh_pending_ = false;
  refreshes_ = 0;
  packets_ = 0;
  header_seen_ = false;
}

bool StreamClient::accepts(uint64_t id) {
  if (id == 0) return false;
  if (id == current_id_) {
    if (pending_view_) begin_view();
    return true;
  }
  return pending_view_ && id == view_id_;
}

bool StreamClient::next_view_due() const {
  if (pending_view_) return false;
  if (current_id_ == 0 || view_complete_) return true;
  if (!coded_ || !have_header_ || view_failed_ || !band_decoder_ || !(rate_bps_ > 0) || !(rtt_ms_ > 0)) return false;
  const uint64_t held = std::min(stop_offset_, band_decoder_->bytes_held());
  const double left_bytes = static_cast<double>(stop_offset_ - held) * (1 + 25.0 / 600);
  return left_bytes * 1000 / rate_bps_ <= rtt_ms_;
}

void StreamClient::cancel(uint64_t request_id) {
  v1::ClientMessage m;
  m.mutable_cancel()->set_request_id(request_id);
  send(m);
}

ProgressiveImage* StreamClient::image_for(Wavelet w, int size, int levels) {
  const auto key = std::make_tuple(static_cast<int>(w), size, levels);
  auto& slot = images_[key];
  if (!slot) slot = std::make_unique<ProgressiveImage>(make_filter_bank(w, size), levels, options_.effort);
  return slot.get();
}

void StreamClient::handle_header(const v1::ViewHeader& h) {
  if (!header_seen_) {
    header_seen_ = true;
    const double sample = ms_since(sent_at_);
    // A pipelined request's header may have waited behind the previous
    // view's frames: then the sample is only an upper bound of the round
    // trip, unless the line idled before the header (a gap longer than the
    // header's own time on the line, view_bytes_ / R, plus 3 ms).
    const double header_ms = rate_bps_ > 0 ? static_cast<double>(view_bytes_) * 1000 / rate_bps_ : 0;
    const bool clean = rtt_sample_clean_ || ms_since(previous_frame_at_) > header_ms + 3;
    if (rtt_ms_ <= 0) {
      rtt_ms_ = sample;
    } else if (clean) {
      rtt_ms_ = 0.7 * rtt_ms_ + 0.3 * sample;
    } else {
      rtt_ms_ = std::min(rtt_ms_, sample);
    }
  }
  if (h.coding() == v1::CODING_EMBEDDED) {
    handle_coded_header(h);
    return;
  }
  require(h.size() >= 2 && h.size() % 2 == 0 && h.size() <= 65536 && h.levels() <= 30 &&
              (h.size() >> h.levels()) >= 2 && h.bands_size() >= 1 && h.bands_size() <= 1 + 3 * 30,
          "bad view header from the server");
  require(h.quantisation() == v1::QUANTISATION_INT16_LE, "unknown quantisation format in view header");
  header_ = h;
  have_header_ = true;
  assembler_.reset(h);
  stage_ = -1;
  stage_work_ms_ = 0;
  const int J = static_cast<int>(h.levels());
  require(J >= 1, "view header with J = 0");
  progressive_ = image_for(parse_wavelet(h.wavelet()), static_cast<int>(h.size()), J);
  progressive_->reset();
  if (progressive_ == decoder_image_) band_decoder_.reset();  // its picture is gone
}

void StreamClient::handle_coded_header(const v1::ViewHeader& h) {
  const uint64_t id = h.request_id();
  try {
    const auto* p = reinterpret_cast<const uint8_t*>(h.layout().data());
    const coding::CodedLayout layout = coding::parse_layout(std::span<const uint8_t>(p, h.layout().size()));
    require(layout.size == static_cast<int>(h.size()) && layout.levels == static_cast<int>(h.levels()) &&
                layout.wavelet == parse_wavelet(h.wavelet()) &&
                layout.finest_level == static_cast<int>(h.finest_level()),
            "coded view: the layout does not match the view header");
    // An open header (version 5) names no length yet: packets run to the
    // ViewDone, which says where the stream ended.
    require(h.stream_open() ? h.stream_bytes() == 0 && h.stream_packets() == 0 && h.stop_offset() == 0
                            : h.resume_offset() <= h.stop_offset() && h.stop_offset() <= h.stream_bytes(),
            "coded view: resume " + std::to_string(h.resume_offset()) + " / stop " + std::to_string(h.stop_offset()) +
                " / stream " + std::to_string(h.stream_bytes()) + " bytes out of order" +
                (h.stream_open() ? " in an open header" : ""));
    ProgressiveImage* image = image_for(layout.wavelet, layout.size, layout.levels);
    if (h.resume_offset() > 0) {
      require(band_decoder_ && decoder_key_ == h.stream_key() && decoder_image_ == image &&
                  band_decoder_->bytes_held() >= h.resume_offset(),
              "coded view: the server resumes at byte " + std::to_string(h.resume_offset()) +
                  " of a stream this client does not hold");
      have_image_ = image_.width == layout.size && refreshes_ == 0;
    } else {
      image->reset();
      band_decoder_ = std::make_unique<BandDecoder>(layout);
      decoder_key_ = h.stream_key();
      decoder_image_ = image;
    }
    progressive_ = image;
  } catch (const Error& e) {
    view_failed_ = true;
    band_decoder_.reset();
    decoder_key_ = 0;
    throw ProtocolError(v1::ERROR_BAD_FRAME, "view " + std::to_string(id) + ": " + e.what(), false, id);
  }
  header_ = h;
  have_header_ = true;
  coded_ = true;
  stream_open_ = h.stream_open();
  stop_offset_ = stream_open_ ? std::numeric_limits<uint64_t>::max() : h.stop_offset();
  // The first packet is shown at once.
  last_refresh_ = Clock::now() - std::chrono::hours(1);
}

void StreamClient::handle_packet(const v1::CodedPacket& packet, const std::function<void(const StageEvent&)>& on_stage) {
  const uint64_t id = packet.request_id();
  if (view_failed_) return;  // the view already ended with an error
  try {
    require(have_header_ && coded_, "coded view: packet without a coded view header");
    require(packet.offset() <= stop_offset_ && packet.payload().size() <= stop_offset_ - packet.offset(),
            "coded view: packet [" + std::to_string(packet.offset()) + ", +" +
                std::to_string(packet.payload().size()) + ") runs past the view's stop offset " +
                std::to_string(stop_offset_));
    const auto* p = reinterpret_cast<const uint8_t*>(packet.payload().data());
    band_decoder_->feed(packet.offset(), std::span<const uint8_t>(p, packet.payload().size()), packet.steps());
  } catch (const Error& e) {
    view_failed_ = true;
    refresh_pending_ = false;
    band_decoder_.reset();
    decoder_key_ = 0;
    throw ProtocolError(v1::ERROR_BAD_FRAME, "view " + std::to_string(id) + ": " + e.what(), false, id);
  }
  const auto now = Clock::now();
  if (packets_ == 0) {
    first_packet_at_ = now;
    first_packet_bytes_ = view_bytes_;
  }
  ++packets_;
  view_payload_ += packet.payload().size();
  psnr_db_ = packet.psnr_db();
  refresh_pending_ = true;
  last_packet_at_ = now;
  last_packet_bytes_ = view_bytes_;
  const bool last = band_decoder_->bytes_held() >= stop_offset_;
  if (last) measure_rate();
  if (last || ms_between(last_refresh_, now) >= options_.refresh_ms) {
    refresh(last, on_stage);
  }
}

void StreamClient::measure_rate() {
  if (packets_ <= 1) return;
  // Downlink rate: bytes after the first packet over the time they took,
  // accumulated over views with a decay (so long views weigh more).
  const double dt = std::chrono::duration<double>(last_packet_at_ - first_packet_at_).count();
  if (dt > 1e-3) {
    rate_bytes_ = 0.7 * rate_bytes_ + static_cast<double>(last_packet_bytes_ - first_packet_bytes_);
    rate_seconds_ = 0.7 * rate_seconds_ + dt;
    rate_bps_ = rate_bytes_ / rate_seconds_;
  }
}

void StreamClient::refresh(bool last, const std::function<void(const StageEvent&)>& on_stage) {
  const auto t0 = Clock::now();
  band_decoder_->refine(*progressive_);
  const auto t1 = Clock::now();
  image_ = progressive_->image();
  const double c2r_ms = ms_since(t1);
  have_image_ = true;
  refresh_pending_ = false;
  last_refresh_ = Clock::now();
  StageEvent e;
  e.request_id = view_id_;
  e.stage = refreshes_++;
  e.level = static_cast<int>(header_.finest_level());
  e.bytes_received = view_bytes_;
  e.ms_since_request = ms_since(sent_at_);
  e.reconstruction_ms = ms_between(t0, t1) + c2r_ms;
  e.c2r_ms = c2r_ms;
  e.last = last;
  e.image = &image_;
  e.coded = true;
  e.stream_bytes = band_decoder_->bytes_held();
  e.steps = band_decoder_->steps_decoded();
  e.psnr_db = psnr_db_;
  e.packets = packets_;
  if (last) {
    coded_ = false;  // nothing more of this view
    view_complete_ = true;
  }
  if (on_stage) on_stage(e);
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
  if (band) handle_band(*band, on_stage);
}

void StreamClient::handle_band(const QuantisedBand& band, const std::function<void(const StageEvent&)>& on_stage) {
  // The assembler checked the band and its slot (index, level, kind, size;
  // each slot once) against the header: the wire edge of the client.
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
  e.request_id = view_id_;
  e.stage = stage;
  e.level = static_cast<int>(header_.levels()) + 1 - stage;
  e.bytes_received = view_bytes_;
  e.ms_since_request = received_ms;
  e.reconstruction_ms = stage_work_ms_ + c2r_ms;
  e.c2r_ms = c2r_ms;
  e.last = bands_received_ == static_cast<size_t>(header_.bands_size());
  if (e.last) view_complete_ = true;
  e.image = &image_;
  stage_work_ms_ = 0;
  if (on_stage) on_stage(e);
}

std::optional<v1::ServerMessage> StreamClient::poll(std::chrono::milliseconds timeout,
                                                    const std::function<void(const StageEvent&)>& on_stage) {
  size_t frame_bytes = 0;
  std::optional<v1::ServerMessage> m;
  const auto deadline = Clock::now() + timeout;
  for (;;) {
    if (!refresh_pending_) {
      m = read_message(timeout, &frame_bytes);
      if (!m) return m;
      break;
    }
    // A coded refresh that is due waits for no message (at least 1 ms per
    // read, so the wait never spins).
    auto wait = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now());
    const auto refresh_at = last_refresh_ + std::chrono::microseconds(static_cast<int64_t>(options_.refresh_ms * 1000));
    if (refresh_pending_) {
      wait = std::min(wait, std::chrono::duration_cast<std::chrono::milliseconds>(refresh_at - Clock::now()) +
                                std::chrono::milliseconds(1));
    }
    m = read_message(std::max(wait, std::chrono::milliseconds(1)), &frame_bytes);
    if (m) break;
    if (refresh_pending_ && Clock::now() >= refresh_at) refresh(false, on_stage);
    if (Clock::now() >= deadline) return m;
  }
  switch (m->body_case()) {
    case v1::ServerMessage::kViewHeader:
      if (accepts(m->view_header().request_id())) {
        last_frame_at_ = Clock::now();
        view_bytes_ += frame_bytes;
        view_header_frame_ = frame_bytes;
        handle_header(m->view_header());
      }
      break;
    case v1::ServerMessage::kBand:
      if (accepts(m->band().request_id())) {
        last_frame_at_ = Clock::now();
        view_bytes_ += frame_bytes;
        handle_chunk(m->band(), on_stage);
      }
      break;
    case v1::ServerMessage::kViewDone:
      if (accepts(m->view_done().request_id())) {
        last_frame_at_ = Clock::now();
        view_bytes_ += frame_bytes;
        view_complete_ = true;
        // A cancel purges the rest of a band in progress; otherwise every
        // band that began must have ended.
        if (assembler_.partial() && !m->view_done().cancelled()) {
          const std::string what = "view done while band " + std::to_string(assembler_.partial_index()) +
                                   " has only " + std::to_string(assembler_.partial_bytes()) +
                                   " bytes: chunks missing";
          close();
          throw ProtocolError(v1::ERROR_BAD_FRAME, what, true, view_id_);
        }
        assembler_.clear();
        if (coded_ && !view_failed_ && !m->view_done().cancelled()) {
          const v1::ViewDone& done = m->view_done();
          if (stream_open_) {
            // The stream's length arrives now: every byte up to it must be held.
            const uint64_t held = band_decoder_->bytes_held();
            if (done.stream_end() != done.stream_bytes() || held != done.stream_end()) {
              view_failed_ = true;
              band_decoder_.reset();
              decoder_key_ = 0;
              throw ProtocolError(v1::ERROR_BAD_FRAME,
                                  "view " + std::to_string(view_id_) + ": open stream done at " +
                                      std::to_string(done.stream_end()) + " of " + std::to_string(done.stream_bytes()) +
                                      " bytes with " + std::to_string(held) +
                                      " held: packets missing",
                                  false, view_id_);
            }
            stop_offset_ = done.stream_end();
            header_.set_stream_bytes(done.stream_bytes());
            header_.set_stream_packets(done.stream_packets());
            header_.set_stop_offset(done.stream_end());
            measure_rate();
          }
          // The view's last picture: at once if packets are waiting, or the
          // held picture when nothing was left to send (everything held, or
          // the target already reached).
          if (band_decoder_->bytes_held() < stop_offset_) {
            view_failed_ = true;
            band_decoder_.reset();
            decoder_key_ = 0;
            throw ProtocolError(v1::ERROR_BAD_FRAME,
                                "view " + std::to_string(view_id_) + ": done before its stop offset " +
                                    std::to_string(stop_offset_) + ": packets missing",
                                false, view_id_);
          }
          refresh(true, on_stage);
        }
        if (header_.coding() == v1::CODING_EMBEDDED && !view_failed_ && !m->view_done().cancelled() && packets_ > 0) {
          view_overhead_bytes_ = static_cast<double>(view_header_frame_ + frame_bytes);
          packet_overhead_bytes_ =
              static_cast<double>(view_packet_frames_ - std::min(view_packet_frames_, view_payload_)) / packets_;
        }
      }
      break;
    case v1::ServerMessage::kPacket:
      if (accepts(m->packet().request_id())) {
        last_frame_at_ = Clock::now();
        view_bytes_ += frame_bytes;
        view_packet_frames_ += frame_bytes;
        handle_packet(m->packet(), on_stage);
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
      if (summary.header.stream_open() && !summary.done.cancelled()) {
        // An open header's length, as the ViewDone says (stream_open stays set).
        summary.header.set_stream_bytes(summary.done.stream_bytes());
        summary.header.set_stream_packets(summary.done.stream_packets());
        summary.header.set_stop_offset(summary.done.stream_end());
      }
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
