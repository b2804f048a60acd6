#pragma once
// StreamClient: one client session of the streaming protocol
// (docs/protocol.md), for fwvr-client, the tests, the benchmarks and the
// GLFW viewer.
//
// Synchronous and single-threaded: one thread owns the object and calls every
// method (a viewer runs it on a network thread and hands it view requests
// through its own queue). Every blocking call takes a timeout, implemented
// with Asio's run_for on a private io_context, and throws fwvr::Error when
// it expires or the server answers with an error.
//
// Views: request_view() sends a ViewRequest and makes it the current view,
// superseding the previous one (its late bands, already in flight, are
// ignored by request id: the server stops sending them). poll() receives
// one message; bands of the current view go into a ProgressiveImage (the
// engine's nonpyramidal FWR + one c2r per stage), and each completed stage
// (the approximation, then every level whose three details have arrived) is
// reported as a StageEvent with its image and timings. With protocol
// version 2 a band arrives in chunks; a BandAssembler (common/wire.h) checks
// and joins them, and the band goes to the ProgressiveImage only when its
// last chunk has arrived (so stages complete exactly as with whole bands). A
// partial band of a superseded view is dropped; a malformed chunk sequence
// closes the connection with a ProtocolError(BAD_FRAME).
//
// Protocol v3 coded views (CODING_EMBEDDED, the default): CodedPackets feed a
// BandDecoder (client/band_decoder.h) as they arrive; the picture is refined
// (decoder changes into the ProgressiveImage, one c2r) at most once per
// options.refresh_ms while packets keep coming, and at once for the view's
// last packet, each refresh a StageEvent (stage = refresh number). With
// version 5 a header may be open (ViewHeader.stream_open: the server sends
// it before the stream is coded to its end): the view's last picture then
// comes with its ViewDone, which must end at the bytes held, and
// ViewSummary.header gets the stream's length from it. The client
// keeps the decoder of its last coded view and, unless ViewParams.resume is
// false, tells the server in each request what it holds of that stream
// (CacheState): a request for the same view (e.g. the settled one after an
// interacting one) then continues from those bytes. A payload the decoder
// refuses ends that view with a ProtocolError(BAD_FRAME, not fatal, naming the
// request): the connection stays open and the next request works. The client
// measures the link (downlink bytes per second over each coded view's
// packets, and request -> first frame) and sends both with interacting
// requests that give a frame interval, so the server sizes their budget.
//
// Pipelined drags (ViewParams.pipelined): next_view_due() says when the next
// interacting request should leave so that its first frame arrives as the
// current view's last one does, hiding the round trip; such a request asks
// the server to queue it behind the current view (after_current), and the
// client goes on decoding and reporting the current view's frames (under its
// own request id) until the first frame of the new one arrives.
//
// TLS (options.tls, common/tls.h): after the TCP connect, a handshake under
// the same timeout, verifying the server's certificate against the CA file
// (or the system store) and its name against options.tls.server_name or the
// host; a failed check throws TlsVerifyError. A plaintext client that gets
// TLS bytes back (a TLS server's alert) throws an Error saying so, at once.

#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>

#include <chrono>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <tuple>
#include <vector>

#include "client/band_decoder.h"
#include "client/progressive_image.h"
#include "client/view_params.h"
#include "common/fft.h"
#include "common/geometry.h"
#include "common/image.h"
#include "common/tls.h"
#include "common/wire.h"
#include "proto/fwvr.pb.h"

namespace fwvr {

struct StreamClientOptions {
  std::string host = "127.0.0.1";
  uint16_t port = 0;
  int viewport_width = 0;           // pixels of the display area; 0 = unknown (no limit)
  int viewport_height = 0;
  std::string token;
  TlsClientOptions tls;             // off: plaintext
  std::string client_name = "fwvr-client";
  uint32_t max_version = kProtocolVersion;
  uint32_t min_version = kMinProtocolVersion;
  size_t max_frame_bytes = kDefaultMaxServerFrameBytes;
  std::chrono::milliseconds timeout{10000};  // connect and each blocking exchange
  FftEffort effort = FftEffort::kEstimate;
  int receive_buffer = 0;           // SO_RCVBUF before connecting; 0 = OS default
  double refresh_ms = 40;           // coded views: at most one picture per this many ms (25 Hz) while packets arrive
  // Settled requests ask for the compact coded header as interacting ones
  // always do (ViewRequest.compact_header: no band list, coder, dataset or
  // frame; ~225 bytes less before the first picture, 14 ms at 128 kbit/s).
  // For clients that read none of those (the viewer); ViewSummary.header
  // then lacks them.
  bool compact_headers = false;
};

// The ViewRequest that carries `params` (negative sizes and levels sent as 0).
v1::ViewRequest make_view_request(const ViewParams& params, uint64_t request_id);

// One refinement stage of the current view.
struct StageEvent {
  uint64_t request_id = 0;
  int stage = 0;                    // 0 = approximation, s = after the details of level J - s + 1
  int level = 0;                    // finest level included (J + 1: approximation only)
  uint64_t bytes_received = 0;      // frames of this view so far, prefixes included
  double ms_since_request = 0;      // request sent -> this stage's last band received
  double reconstruction_ms = 0;     // dequantise + FWR add of this stage's bands + c2r
  double c2r_ms = 0;                // the inverse FFT alone
  bool last = false;                // no more bands will follow for this view
  const Image* image = nullptr;     // valid until the next poll()
  // Coded views (protocol v3).
  bool coded = false;
  uint64_t stream_bytes = 0;        // bytes of the view's stream held (resumed ones included)
  uint64_t steps = 0;               // schedule steps decoded
  float psnr_db = 0;                // the server's estimate for those bytes
  int packets = 0;                  // packets of this view decoded so far
};

struct ViewSummary {
  uint64_t request_id = 0;
  v1::ViewHeader header;
  v1::ViewDone done;
  std::vector<StageEvent> stages;   // image pointers cleared
  Image final_image;
  uint64_t bytes_received = 0;
  double ms_total = 0;
};

class StreamClient {
 public:
  using Clock = std::chrono::steady_clock;

  explicit StreamClient(StreamClientOptions options);
  ~StreamClient();
  StreamClient(const StreamClient&) = delete;
  StreamClient& operator=(const StreamClient&) = delete;

  // Connects and (with send_hello) exchanges hellos. Throws fwvr::Error (a
  // ProtocolError when the server refuses).
  void connect(bool send_hello = true);
  const v1::ServerHello& server_hello() const { return server_hello_; }

  std::vector<v1::DatasetSummary> list_datasets();
  v1::DatasetInfo open_dataset(const std::string& name);

  // Sends a view request (new id) and makes it the current view.
  uint64_t request_view(const ViewParams& params);
  void cancel(uint64_t request_id);

  // Receives and handles one message, waiting up to `timeout`. Returns the
  // message (nullopt on timeout). Stages of the current view go to
  // `on_stage`. An ErrorReply is returned as a message, not thrown; a fatal
  // one closes the connection.
  std::optional<v1::ServerMessage> poll(std::chrono::milliseconds timeout,
                                        const std::function<void(const StageEvent&)>& on_stage = {});

  // Runs poll() until view `id` is done. Throws on an error about it, a fatal
  // error, or a timeout between messages.
  ViewSummary receive_view(uint64_t id, const std::function<void(const StageEvent&)>& on_stage = {});
  // request_view + receive_view.
  ViewSummary render(const ViewParams& params, const std::function<void(const StageEvent&)>& on_stage = {});

  uint64_t current_request() const { return current_id_; }
  // The drag rule with the round trip hidden: true when no view is in
  // flight or the current one is complete, or when it is a coded view whose
  // header has arrived and whose remaining frames, at the measured rate R,
  // take no longer than the measured request -> first frame time T:
  //   (stop_offset - bytes held) (1 + 25 / 600) / R <= T
  // (25 bytes of frame per packet of <= 600). False while a pipelined
  // request waits for its first frame (one request ahead at most), and
  // while R or T is unmeasured (then: after completion, as before).
  bool next_view_due() const;
  // Link measurements (0 until measured): downlink bytes per second and
  // request -> first frame of a view, smoothed over views.
  double measured_bytes_per_second() const { return rate_bps_; }
  double measured_round_trip_ms() const { return rtt_ms_; }
  const Image* current_image() const { return have_image_ ? &image_ : nullptr; }
  bool connected() const;
  void close();

  // Raw access for protocol tests and tools: send bytes or one message,
  // read one message (no handling).
  void send_raw(const std::string& bytes);
  void send(const v1::ClientMessage& message);
  std::optional<v1::ServerMessage> read_message(std::chrono::milliseconds timeout, size_t* frame_bytes = nullptr);

 private:
  void run_for(std::chrono::milliseconds timeout, const bool& done);
  void handle_header(const v1::ViewHeader& header);
  void handle_chunk(const v1::Band& chunk, const std::function<void(const StageEvent&)>& on_stage);
  void handle_band(const QuantisedBand& band, const std::function<void(const StageEvent&)>& on_stage);
  void handle_coded_header(const v1::ViewHeader& header);
  void handle_packet(const v1::CodedPacket& packet, const std::function<void(const StageEvent&)>& on_stage);
  // Coded: refine the picture and report it (last: the view's final one).
  void refresh(bool last, const std::function<void(const StageEvent&)>& on_stage);
  // The downlink rate from the current view's packets (at its last one).
  void measure_rate();
  ProgressiveImage* image_for(Wavelet wavelet, int size, int levels);
  // Frames of request `id` are handled when it is the current request (its
  // first frame starts the view: begin_view) or, while a pipelined request
  // has not started yet, the view still arriving.
  bool accepts(uint64_t id);
  void begin_view();
  v1::ServerMessage expect(v1::ServerMessage::BodyCase body, const char* what);

  StreamClientOptions options_;
  boost::asio::io_context io_;
  std::shared_ptr<boost::asio::ssl::context> tls_context_;  // options_.tls.enabled
  Transport transport_;
  bool received_any_ = false;       // a byte has arrived on this connection
  FrameDecoder decoder_;
  std::vector<char> read_buffer_;
  v1::ServerHello server_hello_;

  // Current view. current_id_ is the newest request; view_id_ the view whose
  // frames the state below describes (the previous one while a pipelined
  // request has not started: pending_view_).
  uint64_t next_id_ = 1;
  uint64_t current_id_ = 0;
  uint64_t view_id_ = 0;
  bool pending_view_ = false;
  Clock::time_point pending_sent_at_;
  bool view_complete_ = false;      // view_id_'s last picture has been reported (or it ended)
  bool view_interacting_ = false;   // view_id_ was requested as interacting
  bool requested_interacting_ = false;  // current_id_ was
  Clock::time_point last_frame_at_; // arrival of view_id_'s latest frame
  Clock::time_point previous_frame_at_;  // the previous view's last frame, when this view began
  Clock::time_point sent_at_;
  uint64_t view_bytes_ = 0;
  bool have_header_ = false;
  v1::ViewHeader header_;
  BandAssembler assembler_;         // checks and joins the current view's bands (each slot once)
  int stage_ = 0;
  double stage_work_ms_ = 0;
  size_t bands_received_ = 0;
  // ProgressiveImage per (wavelet, M, J): FFT plans and filter tables are
  // made once and reused by later views of the same shape.
  std::map<std::tuple<int, int, int>, std::unique_ptr<ProgressiveImage>> images_;
  ProgressiveImage* progressive_ = nullptr;
  Image image_;
  bool have_image_ = false;

  // Coded view (protocol v3).
  bool coded_ = false;
  bool view_failed_ = false;        // the decoder refused a packet: the rest of the view is ignored
  std::unique_ptr<BandDecoder> band_decoder_;
  uint64_t decoder_key_ = 0;        // stream key of band_decoder_'s bytes
  ProgressiveImage* decoder_image_ = nullptr;  // the picture band_decoder_ refines
  uint64_t stop_offset_ = 0;       // open header: no limit until the ViewDone
  bool stream_open_ = false;        // the header was open (version 5): the ViewDone ends the view
  bool refresh_pending_ = false;
  int refreshes_ = 0;
  int packets_ = 0;
  float psnr_db_ = 0;
  Clock::time_point last_refresh_;
  Clock::time_point first_packet_at_;
  uint64_t first_packet_bytes_ = 0; // view bytes when the first packet arrived
  Clock::time_point last_packet_at_;
  uint64_t last_packet_bytes_ = 0;  // view bytes when the latest packet arrived
  bool header_seen_ = false;        // for the round-trip measurement
  double rate_bps_ = 0;
  double rate_bytes_ = 0, rate_seconds_ = 0;  // decayed sums behind rate_bps_
  double rtt_ms_ = 0;
  bool rtt_sample_clean_ = true;    // the request left with nothing of another view to come first
  uint64_t view_payload_ = 0;       // packet payload bytes of this view
  uint64_t view_packet_frames_ = 0; // its packet frames, prefixes included
  uint64_t view_header_frame_ = 0;  // its header frame
  // The last coded view's frame bytes beyond its payload: header + ViewDone,
  // and per packet (~300 and ~25 at 256^2, J = 3, before measured).
  double view_overhead_bytes_ = 300;
  double packet_overhead_bytes_ = 25;
};

}  // namespace fwvr
