"""FrameAnswer: a node's answer to a repeated frame is the same message, sent again."""

from evshield_base.rosnode import FrameAnswer


class FakePublisher:
    def __init__(self):
        self.sent = []

    def publish(self, msg):
        self.sent.append(msg)


def test_repeated_frame_gets_the_kept_answer_again():
    pub = FakePublisher()
    ans = FrameAnswer(pub)
    assert not ans.resend(0)                 # nothing answered yet
    ans.publish(0, "answer 0")
    assert ans.resend(0) and pub.sent == ["answer 0", "answer 0"]
    ans.publish(1, "answer 1")
    assert not ans.resend(0)                 # an older frame is not answered again
    assert not ans.resend(2) and pub.sent[-1] == "answer 1"


def test_kept_but_unsent_answer_goes_out_on_the_repeat():
    pub = FakePublisher()
    ans = FrameAnswer(pub)
    ans.keep(5, "answer 5")
    assert pub.sent == []
    assert ans.resend(5) and pub.sent == ["answer 5"]
