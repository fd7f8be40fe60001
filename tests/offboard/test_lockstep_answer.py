"""The answer to a lockstep frame goes out after everything the frame set going has run (offboard/lockstep.py):
``REACTION_TURNS`` turns of the event loop after the frame, whatever else the loop has to do."""

from __future__ import annotations

import asyncio
import contextlib

from pvtol_mav.offboard.lockstep import REACTION_TURNS, AnswerAfterReactions


def test_the_answer_follows_the_reactions_of_the_sequence_however_many_turns_they_take() -> None:
    sent: list[str] = []

    async def main() -> None:
        loop = asyncio.get_running_loop()
        ack: asyncio.Future[None] = loop.create_future()
        heard = asyncio.Event()
        answers = AnswerAfterReactions(lambda: sent.append("setpoint"))

        async def sequence() -> None:
            # as the set-up does: a command's ACK through asyncio.wait_for, then a wait on the next message
            await asyncio.wait_for(ack, 5.0)
            sent.append("next command")
            await asyncio.wait_for(heard.wait(), 5.0)
            sent.append("the command after")
            await asyncio.sleep(3600)

        task = loop.create_task(sequence())
        await asyncio.sleep(0)

        def receive() -> None:  # one read of the socket: the ACK, then the frame
            ack.set_result(None)
            answers.request()
            answers.request()  # a second sample before the answer: one answer, for the newest

        loop.call_soon(receive)
        await asyncio.sleep(0.05)
        loop.call_soon(lambda: (heard.set(), answers.request()))
        await asyncio.sleep(0.05)
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task

    asyncio.run(main())
    assert sent == ["next command", "setpoint", "the command after", "setpoint"]


def test_a_task_that_never_waits_neither_holds_the_answer_back_nor_moves_it() -> None:
    sent: list[int] = []

    async def main() -> None:
        loop = asyncio.get_running_loop()
        turns = 0

        async def spin() -> None:
            nonlocal turns
            while True:
                turns += 1
                await asyncio.sleep(0)

        task = loop.create_task(spin())
        answers = AnswerAfterReactions(lambda: sent.append(turns))
        loop.call_soon(answers.request)
        await asyncio.sleep(0.2)
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        assert answers.deferred_turns == REACTION_TURNS

    asyncio.run(main())
    # the spinning task ran once a turn: the answer went out REACTION_TURNS turns after the request, to the turn
    assert sent == [REACTION_TURNS + 2]  # (it ran in the turn of the request too, and before the answer in the last)
